# Shared wiring: one effective config file per stage (corpus inventory + tier names + that
# stage's own section), so a parameter change reruns only that stage and what depends on it.
from pathlib import Path

ALL_TARGETS = []
#: config section each stage reads (None: only the corpus sections)
STAGE_SECTIONS = {
    "synth": None, "parse": None, "augment": "augment", "train_da": "train_da", "extract": "extractor",
    "simulator": "simulator", "policy": "policy", "evaluate": "evaluate",
}


def stage_config(stage):
    return f"{PROC}/config/{stage}.yaml"


def raw_annotations():
    """Committed corpora: the .eaf files themselves; synthetic ones: the synth rule's report."""
    if config.get("synth"):
        return f"{RAW}/synth_report.json"
    return sorted(str(p) for p in Path(RAW).glob("*.eaf"))


rule stage_config:
    output:
        f"{PROC}/config/{{stage}}.yaml",
    wildcard_constraints:
        stage="|".join(STAGE_SECTIONS),
    params:
        sections=lambda wc: {
            "inventory": config.get("inventory"),
            "tiers": config.get("tiers"),
            **({STAGE_SECTIONS[wc.stage]: config.get(STAGE_SECTIONS[wc.stage])} if STAGE_SECTIONS[wc.stage] else {}),
        },
    log:
        f"{LOGS}/stage_config_{{stage}}.log",
    threads: 1
    resources:
        mem_mb=200,
        runtime=5,
    run:
        from corpus_tools.config import write_stage_config

        write_stage_config(output[0], params.sections, log[0])
