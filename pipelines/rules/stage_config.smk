# One effective config file per stage (see STAGE_SECTIONS in common.smk). A shell job, not a `run:`
# block: Snakemake spawns every `run:` job as a second Snakemake process parsing the whole workflow.
import json


localrules:
    stage_config,


rule stage_config:
    output:
        f"{PROC}/config/{{stage}}.yaml",
    wildcard_constraints:
        stage="|".join(STAGE_SECTIONS),
    params:
        sections=lambda wc: json.dumps({
            "inventory": config.get("inventory"),
            "tiers": config.get("tiers"),
            **{section: config.get(section) for section in STAGE_SECTIONS[wc.stage]},
        }, sort_keys=True),
    log:
        f"{LOGS}/stage_config_{{stage}}.log",
    benchmark:
        f"{LOGS}/benchmarks/stage_config_{{stage}}.tsv",
    threads: 1
    conda:
        CONDA_ENV
    resources:
        mem_mb=200,
        runtime=5,
    shell:
        "corpus-tools stage-config --sections {params.sections:q} --out {output} --log {log}"
