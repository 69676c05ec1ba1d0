# Shared wiring: one effective config file per stage (corpus inventory + tier names + that
# stage's own section), so a parameter change reruns only that stage and what depends on it.
import os
from pathlib import Path

ALL_TARGETS = []
CONDA_ENV = "../envs/corpus-tools.yaml"
#: config sections each stage reads besides the corpus sections (inventory, tiers)
STAGE_SECTIONS = {
    "synth": (), "parse": ("anvil",), "split": ("split",), "augment": ("augment",), "train_da": ("train_da",),
    "extract": ("extractor",), "simulator": ("simulator",), "fidelity": ("fidelity",), "dagger": ("dagger",),
    "dqn": ("dqn",), "record": ("record",), "evaluate": ("evaluate",), "study": ("study",),
}


def stage_config(stage):
    return f"{PROC}/config/{stage}.yaml"


def raw_annotations():
    """Committed corpora: the .eaf / .anvil files themselves; synthetic ones: the synth rule's report."""
    if config.get("synth"):
        return [f"{RAW}/synth_report.json"]
    return sorted(str(p) for p in Path(RAW).iterdir() if p.suffix in (".eaf", ".anvil"))
