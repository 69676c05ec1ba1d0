# Behaviour-cloned ELD simulator (with synthetic misunderstandings) and its fidelity report.
SIMULATOR = f"{MODELS}/simulator"
FIDELITY = f"{RESULTS}/fidelity"


rule fit_simulator:
    input:
        tables=[TABLES["moves"], TABLES["tasks"]],
        splits=SESSION_SPLIT,
        config=stage_config("simulator"),
    output:
        directory(SIMULATOR),
    params:
        tables=lambda w, input: os.path.dirname(input.tables[0]),
    log:
        f"{LOGS}/fit_simulator.log",
    benchmark:
        f"{LOGS}/benchmarks/fit_simulator.tsv",
    threads: 1
    conda:
        CONDA_ENV
    resources:
        mem_mb=2000,
        runtime=15,
    shell:
        "OMP_NUM_THREADS=1 corpus-tools fit-simulator --tables {params.tables} --splits {input.splits}"
        " --config {input.config}"
        " --out {output} > {log} 2>&1"


rule fidelity:
    input:
        tables=[TABLES["moves"], TABLES["tasks"]],
        splits=SESSION_SPLIT,
        simulator=SIMULATOR,
        config=stage_config("fidelity"),
    output:
        report(directory(FIDELITY), patterns=["{name}.png"], caption="../report/fidelity.rst",
               category="User simulator"),
    params:
        tables=lambda w, input: os.path.dirname(input.tables[0]),
    log:
        f"{LOGS}/fidelity.log",
    benchmark:
        f"{LOGS}/benchmarks/fidelity.tsv",
    threads: 1
    conda:
        CONDA_ENV
    resources:
        mem_mb=2000,
        runtime=15,
    shell:
        "OMP_NUM_THREADS=1 corpus-tools fidelity --tables {params.tables} --splits {input.splits}"
        " --simulator {input.simulator} --config {input.config} --out {output} > {log} 2>&1"


ALL_TARGETS += [SIMULATOR, FIDELITY]
