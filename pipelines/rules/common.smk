# Shared wiring: the effective corpus config (inventory + tier names) every stage reads,
# and the list of final targets that the stage files extend.
from pathlib import Path

CORPUS_CONFIG = f"{PROC}/corpus_config.yaml"
ALL_TARGETS = []


def raw_annotations():
    """Committed corpora: the .eaf files themselves; synthetic ones: the synth rule's report."""
    if config.get("synth"):
        return f"{RAW}/synth_report.json"
    return sorted(str(p) for p in Path(RAW).glob("*.eaf"))


rule corpus_config:
    output:
        CORPUS_CONFIG,
    params:
        inventory=config.get("inventory", {}),
        tiers=config.get("tiers", {}),
    log:
        f"{LOGS}/corpus_config.log",
    threads: 1
    resources:
        mem_mb=200,
        runtime=5,
    run:
        from corpus_tools.config import write_corpus_config

        write_corpus_config(output[0], params.inventory, params.tiers, log[0])
