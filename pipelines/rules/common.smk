# Shared wiring: one effective config file per stage (corpus inventory + tier names + that
# stage's own section), so a parameter change reruns only that stage and what depends on it.
from pathlib import Path

ALL_TARGETS = []
#: config sections each stage reads besides the corpus sections (inventory, tiers)
STAGE_SECTIONS = {
    "synth": (), "parse": (), "augment": ("augment",), "train_da": ("train_da",), "extract": ("extractor",),
    "simulator": ("simulator",), "policy": ("dagger", "dqn"), "evaluate": ("evaluate",),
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
            **{section: config.get(section) for section in STAGE_SECTIONS[wc.stage]},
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
