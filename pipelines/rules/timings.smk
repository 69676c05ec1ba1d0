# Where the rebuild spent its time: every job's benchmark file (seconds, CPU seconds, peak memory)
# as one table and one bar plot in the HTML report. Runs after every other target, so the files of
# this run's jobs are all written; jobs that were up to date keep the figures of their last run.
BENCHMARKS = f"{LOGS}/benchmarks"
TIMINGS = f"{RESULTS}/timings"


localrules:
    timings,


rule timings:
    input:
        ALL_TARGETS,
    output:
        report(directory(TIMINGS), patterns=["{name}.png", "{name}.md"], caption="../report/timings.rst",
               category="Timings"),
    params:
        folder=BENCHMARKS,
    log:
        f"{LOGS}/timings.log",
    benchmark:
        f"{LOGS}/timings.tsv",  # outside BENCHMARKS: the summary does not read its own (unfinished) file
    threads: 1
    conda:
        CONDA_ENV
    resources:
        mem_mb=500,
        runtime=5,
    shell:
        "corpus-tools timings {params.folder} --out {output} > {log} 2>&1"
