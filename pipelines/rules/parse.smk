# EAF annotations -> sessions / tasks / moves / da_examples Parquet tables, in parse's own folder
# (parse publishes it whole, with the report, and refuses folders holding other stages' files).
TABLES = {t: f"{PROC}/tables/{t}.parquet" for t in ("sessions", "tasks", "moves", "da_examples")}


rule parse:
    input:
        raw=raw_annotations(),
        config=stage_config("parse"),
    output:
        **TABLES,
        report=f"{PROC}/tables/parse_report.json",
    params:
        raw=lambda w, input: os.path.dirname(input.raw[0]),
        out=lambda w, output: os.path.dirname(output.report),
    log:
        f"{LOGS}/parse.log",
    benchmark:
        f"{LOGS}/benchmarks/parse.tsv",
    threads: 1
    conda:
        CONDA_ENV
    resources:
        mem_mb=2000,
        runtime=10,
    shell:
        "corpus-tools parse {params.raw} --out {params.out} --config {input.config}"
        " --report {output.report} > {log} 2>&1"


ALL_TARGETS += list(TABLES.values())
