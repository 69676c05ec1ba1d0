# One effective config file per stage (see STAGE_SECTIONS in common.smk).


localrules:
    stage_config,


rule stage_config:
    output:
        f"{PROC}/config/{{stage}}.yaml",
    wildcard_constraints:
        stage="|".join(STAGE_SECTIONS),
    params:
        sections=lambda wc: {
            "inventory": config.get("inventory"),
            "tiers": config.get("tiers"),
            **{section: config.get(section) for section in STAGE_SECTIONS[wc.stage]},
        },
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
    run:
        from corpus_tools.core.config import write_stage_config

        write_stage_config(output[0], params.sections, log[0])
