# Synthetic corpora only (config `synth:` set): generate the .eaf files into raw_dir.
if config.get("synth"):

    rule synth:
        input:
            stage_config("synth"),
        output:
            report=f"{RAW}/synth_report.json",
        params:
            preset=config["synth"]["preset"],
            seed=f"--seed {config['synth']['seed']}" if "seed" in config["synth"] else "",
            out=lambda w, output: os.path.dirname(output.report),
        log:
            f"{LOGS}/synth.log",
        benchmark:
            f"{LOGS}/benchmarks/synth.tsv",
        threads: 1
        resources:
            mem_mb=1000,
            runtime=10,
        shell:
            "corpus-tools synth --preset {params.preset} {params.seed} --config {input}"
            " --out {params.out} > {log} 2>&1"
