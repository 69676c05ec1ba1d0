# Evaluation of every policy on the same seeds (the seed's Tables I and II): clean, user-study
# perception noise, deaf, end to end (held-out utterances through the pipeline's own DA classifier
# and extractor) and the oracle ablation; training curves, the policy table, plots and MCAP. The
# eligible sets come from the held-out test sessions of the tables (--tables, --splits); the
# exhaustive-search script is a baseline in every table.
EVALUATION = f"{RESULTS}/evaluation"


rule evaluate:
    input:
        POLICIES,
        simulator=SIMULATOR,
        da_model=DA_MODEL,
        extractor=EXTRACTOR,
        tables=[TABLES["moves"], TABLES["tasks"]],
        splits=SESSION_SPLIT,
        config=stage_config("evaluate"),
    output:
        report(directory(EVALUATION), patterns=["{name}.png", "{name}.md"],
               caption="../report/evaluation.rst", category="Evaluation"),
    params:
        expert=f"{POLICY_DIR}/dagger_s{SEEDS[0]}/expert.json",
        seeds=" ".join(str(s) for s in SEEDS),
        corpus=CORPUS,
        tables=lambda w, input: os.path.dirname(input.tables[0]),
        policies=lambda wildcards: " ".join(
            f"--policy {name}={spec}"
            for name, spec in [
                ("random", "random"),
                ("rule", "rule"),
                ("exhaustive", "exhaustive"),
                ("expert", f"expert:{POLICY_DIR}/dagger_s{SEEDS[0]}/expert.json"),
                ("dagger_init", f"qnet:{POLICY_DIR}/dagger_s{{seed}}"),
                ("dagger_final", f"qnet:{POLICY_DIR}/dagger_s{{seed}}/final"),
                ("dqn_warm", f"qnet:{POLICY_DIR}/dqn_paper_s{{seed}}/final"),
                ("dqn_cold", f"qnet:{POLICY_DIR}/dqn_cold_s{{seed}}/final"),
                ("dqn_alternative", f"qnet:{POLICY_DIR}/dqn_alternative_s{{seed}}/final"),
            ]
        ),
        curves=lambda wildcards: " ".join(
            f"--curves {name}={POLICY_DIR}/{folder}_s{{seed}}"
            for name, folder in [("dagger", "dagger"), ("dqn_warm", "dqn_paper"), ("dqn_cold", "dqn_cold"),
                                 ("dqn_alternative", "dqn_alternative")]
        ),
    log:
        f"{LOGS}/evaluate.log",
    benchmark:
        f"{LOGS}/benchmarks/evaluate.tsv",
    threads: 1
    conda:
        CONDA_ENV
    resources:
        mem_mb=4000,
        runtime=30,
    shell:
        "OMP_NUM_THREADS=1 corpus-tools evaluate {params.policies} {params.curves}"
        " --expert {params.expert} --simulator {input.simulator} --seeds {params.seeds}"
        " --da-model {input.da_model} --extractor {input.extractor} --tables {params.tables}"
        " --splits {input.splits} --corpus {params.corpus} --config {input.config} --out {output} > {log} 2>&1"


ALL_TARGETS += [EVALUATION]
