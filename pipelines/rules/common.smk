# Shared wiring: one effective config file per stage (corpus inventory + tier names + that
# stage's own sections, as the stage registry corpus_tools/core/stages.py lists them), so a
# parameter change reruns only that stage and what depends on it.
import os
from pathlib import Path

from corpus_tools.core.config import section_from_dict
from corpus_tools.core.stages import workflow_configs
from corpus_tools.evaluation.settings import SimulatedStudyConfig

ALL_TARGETS = []
CONDA_ENV = "../envs/corpus-tools.yaml"
#: config sections each stage's config file holds besides the corpus sections (inventory, tiers)
STAGE_SECTIONS = workflow_configs()
#: the simulated user study (subjects, trials) of the study_trials rule
SIMULATED_STUDY = section_from_dict(SimulatedStudyConfig, config.get("simulated_study"), "pipeline config")


def stage_config(stage):
    return f"{PROC}/config/{stage}.yaml"


def raw_annotations():
    """Committed corpora: the .eaf / .anvil files themselves; synthetic ones: the synth rule's report."""
    if config.get("synth"):
        return [f"{RAW}/synth_report.json"]
    return sorted(str(p) for p in Path(RAW).iterdir() if p.suffix in (".eaf", ".anvil"))
