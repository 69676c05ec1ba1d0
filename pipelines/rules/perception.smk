# Perception: split da_examples, augment the training split, train the ALBERT DA classifier,
# fit and score the action extractor.
SPLIT = f"{PROC}/split/split.parquet"
SESSION_SPLIT = f"{PROC}/split/session_split.parquet"
DA_TRAIN = f"{PROC}/da_train.parquet"
DA_MODEL = f"{MODELS}/da_classifier"
EXTRACTOR = f"{MODELS}/extractor"


rule split:
    input:
        data=TABLES["da_examples"],
        config=stage_config("split"),
    output:
        SPLIT,
        SESSION_SPLIT,
    params:
        out=lambda w, output: os.path.dirname(output[0]),
    log:
        f"{LOGS}/split.log",
    benchmark:
        f"{LOGS}/benchmarks/split.tsv",
    threads: 1
    conda:
        CONDA_ENV
    resources:
        mem_mb=1000,
        runtime=5,
    shell:
        "corpus-tools split --data {input.data} --config {input.config} --out {params.out} > {log} 2>&1"


rule augment:
    input:
        data=SPLIT,
        config=stage_config("augment"),
    output:
        DA_TRAIN,
    log:
        f"{LOGS}/augment.log",
    benchmark:
        f"{LOGS}/benchmarks/augment.tsv",
    threads: 1
    conda:
        CONDA_ENV
    resources:
        mem_mb=2000,
        runtime=15,
    shell:
        "corpus-tools augment --data {input.data} --config {input.config} --out {output} > {log} 2>&1"


rule train_da:
    input:
        data=DA_TRAIN,
        config=stage_config("train_da"),
    output:
        model=report(directory(DA_MODEL), patterns=["{name}.png"],
                     caption="../report/da_classifier.rst", category="Perception"),
    log:
        f"{LOGS}/train_da.log",
    benchmark:
        f"{LOGS}/benchmarks/train_da.tsv",
    threads: 1
    conda:
        CONDA_ENV
    resources:
        mem_mb=4000,
        runtime=30,
    shell:
        "OMP_NUM_THREADS=1 corpus-tools train-da --data {input.data} --config {input.config}"
        " --threads {threads} --out {output.model} > {log} 2>&1"


rule extract:
    input:
        moves=TABLES["moves"],
        splits=SESSION_SPLIT,
        config=stage_config("extract"),
    output:
        directory(EXTRACTOR),
    log:
        f"{LOGS}/extract.log",
    benchmark:
        f"{LOGS}/benchmarks/extract.tsv",
    threads: 1
    conda:
        CONDA_ENV
    resources:
        mem_mb=2000,
        runtime=10,
    shell:
        "corpus-tools extract --moves {input.moves} --splits {input.splits} --config {input.config} --out {output}"
        " > {log} 2>&1"


ALL_TARGETS += [DA_MODEL, EXTRACTOR]
