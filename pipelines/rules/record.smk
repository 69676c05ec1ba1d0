# MCAP recordings: the corpus expert playing HEL against the simulator, and the parsed corpus
# sessions themselves (real timing), viewable side by side in Foxglove.
MCAP_DIR = f"{PROC}/mcap"


rule record_expert:
    input:
        tables=[TABLES["moves"], TABLES["tasks"]],
        splits=SESSION_SPLIT,
        policy=f"{POLICY_DIR}/dagger_s{SEEDS[0]}",
        simulator=SIMULATOR,
        config=stage_config("record"),
    output:
        f"{MCAP_DIR}/expert_simulated.mcap",
    params:
        tables=lambda w, input: os.path.dirname(input.tables[0]),
        corpus=CORPUS,
    log:
        f"{LOGS}/record_expert.log",
    benchmark:
        f"{LOGS}/benchmarks/record_expert.tsv",
    threads: 1
    conda:
        CONDA_ENV
    resources:
        mem_mb=2000,
        runtime=10,
    shell:
        "corpus-tools record --policy expert:{input.policy}/expert.json --simulator {input.simulator}"
        " --tables {params.tables} --splits {input.splits} --corpus-name {params.corpus}"
        " --config {input.config} --out {output} > {log} 2>&1"


rule record_corpus:
    input:
        tables=[TABLES["sessions"], TABLES["tasks"], TABLES["moves"]],
    output:
        directory(f"{MCAP_DIR}/corpus_sessions"),
    params:
        tables=lambda w, input: os.path.dirname(input.tables[0]),
        corpus=CORPUS,
    log:
        f"{LOGS}/record_corpus.log",
    benchmark:
        f"{LOGS}/benchmarks/record_corpus.tsv",
    threads: 1
    conda:
        CONDA_ENV
    resources:
        mem_mb=2000,
        runtime=10,
    shell:
        "corpus-tools record --corpus {params.tables} --corpus-name {params.corpus} --out {output} > {log} 2>&1"


ALL_TARGETS += [f"{MCAP_DIR}/expert_simulated.mcap", f"{MCAP_DIR}/corpus_sessions"]
