# A user study on simulated subjects (the seed's protocol: each subject plays several trials with
# the warm-started DQN interaction manager under the user-study perception noise), analysed like
# a real one: learning effect, component errors (and, for a real study, baseline and questionnaire).
STUDY_TRIALS = f"{RESULTS}/study_trials"
STUDY = f"{RESULTS}/study"


rule study_trials:
    input:
        policy=f"{POLICY_DIR}/dqn_paper_s{SEEDS[0]}",
        expert=f"{POLICY_DIR}/dagger_s{SEEDS[0]}",
        simulator=SIMULATOR,
        tables=[TABLES["moves"], TABLES["tasks"]],
        splits=SESSION_SPLIT,
        config=stage_config("evaluate"),
    output:
        directory(STUDY_TRIALS),
    params:
        tables=lambda w, input: os.path.dirname(input.tables[0]),
        subjects=SIMULATED_STUDY.subjects,
        trials=SIMULATED_STUDY.trials,
        corpus=CORPUS,
        seed=SEEDS[0],
    log:
        f"{LOGS}/study_trials.log",
    benchmark:
        f"{LOGS}/benchmarks/study_trials.tsv",
    threads: 1
    conda:
        CONDA_ENV
    resources:
        mem_mb=2000,
        runtime=15,
    shell:
        "OMP_NUM_THREADS=1 corpus-tools evaluate --policy dqn_warm=qnet:{input.policy}/final"
        " --expert {input.expert}/expert.json --simulator {input.simulator} --episodes 1 --seeds {params.seed}"
        " --record-episodes 0 --corpus {params.corpus} --config {input.config}"
        " --tables {params.tables} --splits {input.splits}"
        " --as-study {params.subjects} --study-trials {params.trials} --out {output} > {log} 2>&1"


rule study:
    input:
        trials=STUDY_TRIALS,
        config=stage_config("study"),
    output:
        report(directory(STUDY), patterns=["{name}.png", "{name}.md"],
               caption="../report/study.rst", category="User study"),
    log:
        f"{LOGS}/study.log",
    benchmark:
        f"{LOGS}/benchmarks/study.tsv",
    threads: 1
    conda:
        CONDA_ENV
    resources:
        mem_mb=1000,
        runtime=5,
    shell:
        "corpus-tools study {input.trials}/trials.csv --config {input.config} --out {output} > {log} 2>&1"


ALL_TARGETS += [STUDY]
