"""The stage registry: every `corpus-tools` stage, the module that runs it, the config sections it
reads and the options it shares with other stages.

One table for the command line (`corpus_tools/cli.py` builds each stage's options from it) and the
workflow (`pipelines/rules/common.smk` takes each rule's config sections from it). Light by
design, the standard library only: modules and config classes are named by dotted path and
imported where needed, so `corpus-tools <stage> --help` and Snakemake's parse stay fast.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

#: config section -> the dataclass that holds it (its fields, types, doc lines and defaults are the truth)
SECTIONS: Mapping[str, str] = {
    "inventory": "corpus_tools.core.config.Inventory",
    "tiers": "corpus_tools.core.config.TierNames",
    "synth": "corpus_tools.corpus.synth.config.SynthConfig",
    "anvil": "corpus_tools.corpus.anvil.AnvilMapping",
    "split": "corpus_tools.corpus.settings.SplitConfig",
    "augment": "corpus_tools.perception.settings.AugmentConfig",
    "train_da": "corpus_tools.perception.settings.DATrainConfig",
    "extractor": "corpus_tools.perception.settings.ExtractorConfig",
    "simulator": "corpus_tools.simulator.settings.SimulatorConfig",
    "fidelity": "corpus_tools.evaluation.settings.FidelityConfig",
    "dagger": "corpus_tools.policy.settings.DAggerConfig",
    "dqn": "corpus_tools.policy.settings.DQNConfig",
    "record": "corpus_tools.evaluation.settings.RecordConfig",
    "evaluate": "corpus_tools.evaluation.settings.EvalConfig",
    "study": "corpus_tools.evaluation.settings.StudyConfig",
    "simulated_study": "corpus_tools.evaluation.settings.SimulatedStudyConfig",
}
#: the sections of the corpus itself, in every stage's config file
CORPUS_SECTIONS = ("inventory", "tiers")
#: sections the workflow reads itself (the study_trials rule), in no stage's config file
WORKFLOW_SECTIONS = ("simulated_study",)
#: the pipeline config's keys that are no section: the workflow's own (core/schema.py types them)
WORKFLOW_KEYS = ("corpus", "raw_dir", "synth", "seeds")
#: the presets the workflow's `synth:` key (preset, seed: what the synth rule passes on) may name
SYNTH_PRESETS = "corpus_tools.corpus.synth.config.PRESETS"
#: options several stages take, declared once in the CLI; a stage's `options` say what each means for it
SHARED_OPTIONS = ("config", "tables", "splits", "simulator", "out")


@dataclass(frozen=True)
class Stage:
    """One `corpus-tools` stage."""

    #: the command, `corpus-tools <name>`
    name: str
    #: the module whose `run(args) -> int` runs it (imported only to run it)
    module: str
    #: one line for `corpus-tools --help` and the stage's --help
    help: str
    #: the config sections it reads besides the corpus ones; their fields become its setting options
    sections: tuple[str, ...] = ()
    #: shared option -> what it is for this stage (SHARED_OPTIONS; the stage takes only these)
    options: Mapping[str, str] = field(default_factory=dict)
    #: the shared options it cannot run without
    required: tuple[str, ...] = ()
    #: dotted path of the light function that adds its own arguments (inputs, modes), if any
    inputs: str | None = None
    #: the workflow's config files for it -> the sections each holds (default: one per section, named by it)
    workflow: Mapping[str, tuple[str, ...]] | None = None
    #: its module's `configure(parser)` declares every option itself (no shared or setting options)
    self_configured: bool = False

    def workflow_configs(self) -> Mapping[str, tuple[str, ...]]:
        return self.workflow if self.workflow is not None else {s: (s,) for s in self.sections}


STAGES: tuple[Stage, ...] = (
    Stage("stage-config", "corpus_tools.core.stage_config",
          "write one stage's effective config file (the workflow's per-stage writer)",
          options={"out": "the stage config file to write (YAML)"}, required=("out",),
          inputs="corpus_tools.core.stage_config.configure"),
    Stage("config-schema", "corpus_tools.core.schema",
          "write the pipeline config's JSON schema (pipelines/config/schema.yaml) from the config classes",
          options={"out": "the schema file to write (YAML; default: standard output)"}),
    Stage("synth", "corpus_tools.corpus.synth.cli",
          "generate a synthetic Find-task corpus as ELAN .eaf (or Anvil) files",
          sections=("synth",), workflow={"synth": ()}, self_configured=True),
    Stage("parse", "corpus_tools.corpus.parse",
          "parse .eaf/.anvil annotations into the sessions/tasks/moves/da_examples tables",
          sections=("anvil",), options={"config": "its tier names, inventory and anvil tracks", "out": "the tables"},
          required=("out",), inputs="corpus_tools.corpus.parse.configure", workflow={"parse": ("anvil",)}),
    Stage("split", "corpus_tools.corpus.split",
          "80/10/10 stratified (or by-session) split of da_examples",
          sections=("split",), options={"config": "", "out": "split.parquet and session_split.parquet"},
          required=("out",), inputs="corpus_tools.corpus.settings.split_inputs"),
    Stage("augment", "corpus_tools.perception.augment",
          "augment the training split of da_examples with nlpaug",
          sections=("augment",), options={"config": "its inventory's scene words are protected too",
                                          "out": "the augmented table (Parquet)"},
          required=("out",), inputs="corpus_tools.perception.settings.augment_inputs"),
    Stage("train-da", "corpus_tools.perception.train_da",
          "train the ALBERT dialogue-act classifier on any (text, label) table",
          sections=("train_da",), options={"config": "", "out": "the model folder"}, required=("out",),
          inputs="corpus_tools.perception.settings.train_da_inputs"),
    Stage("predict-da", "corpus_tools.perception.classifier",
          "classify utterances with a trained DA classifier folder",
          options={"out": "the --input table with pred_label and pred_prob columns"},
          inputs="corpus_tools.perception.settings.predict_da_inputs"),
    Stage("extract", "corpus_tools.perception.extractor",
          "run/evaluate the NLTK action extractor on the moves table",
          sections=("extractor",), options={"config": "", "splits": "the lexicon is learned on train "
                                                                   "and val, scored on test",
                                            "out": "lexicon, metrics and extractions"},
          required=("out",), inputs="corpus_tools.perception.settings.extract_inputs",
          workflow={"extract": ("extractor",)}),
    Stage("fit-simulator", "corpus_tools.simulator.bc_user",
          "fit the behaviour-cloned ELD user simulator",
          sections=("simulator",), options={"config": "", "tables": "moves and tasks to fit on",
                                            "splits": "train fits, val stops early, test is held out",
                                            "out": "the model folder"},
          required=("tables", "out")),
    Stage("record", "corpus_tools.evaluation.record",
          "record simulated episodes or corpus sessions to MCAP",
          sections=("record",), options={"config": "", "tables": "realise ELD's words from its corpus utterances "
                                                                 "(default: templates)",
                                         "splits": "the utterance pool uses its test sessions",
                                         "simulator": "ELD (default: the rule user)",
                                         "out": "FILE.mcap (--policy) or a folder (--corpus)"},
          required=("out",), inputs="corpus_tools.evaluation.settings.record_inputs"),
    Stage("fidelity", "corpus_tools.evaluation.fidelity",
          "compare simulated dialogues with held-out corpus dialogues",
          sections=("fidelity",), options={"config": "", "tables": "moves and tasks of the corpus",
                                           "splits": "its test sessions are the corpus side",
                                           "simulator": "the simulated ELD", "out": "fidelity.json, fidelity.png"},
          required=("tables", "simulator", "out")),
    Stage("train-policy", "corpus_tools.policy.train_policy",
          "train the interaction manager (dagger | dqn)",
          sections=("dagger", "dqn"), options={"config": "the section of --algo is read",
                                               "tables": "moves and tasks: the corpus expert",
                                               "splits": "the expert is fit on its train and val "
                                                         "sessions",
                                               "simulator": "ELD (default: the rule user)", "out": "the run folder"},
          required=("out",), inputs="corpus_tools.policy.settings.train_policy_inputs"),
    Stage("evaluate", "corpus_tools.evaluation.evaluate",
          "evaluate policies like the seed's Tables I and II",
          sections=("evaluate",), options={"config": "", "tables": "(required) the eligible sets and the end-to-end "
                                                                   "utterance pool come from their held-out test sessions",
                                           "splits": "the eligible sets and the end-to-end utterance pool use "
                                                     "its test sessions",
                                           "simulator": "ELD (default: the rule user)", "out": "the report folder"},
          required=("out",), inputs="corpus_tools.evaluation.settings.evaluate_inputs"),
    Stage("study", "corpus_tools.evaluation.study",
          "analyse a user study: learning effect, baseline, errors, questionnaire",
          sections=("study",), options={"config": "", "out": "the report folder"}, required=("out",),
          inputs="corpus_tools.evaluation.settings.study_inputs"),
    Stage("chat", "corpus_tools.evaluation.chat",
          "play ELD by typing; a trained policy answers as HEL",
          options={"config": "its inventory"}, inputs="corpus_tools.evaluation.chat.configure"),
    Stage("timings", "corpus_tools.evaluation.timings",
          "where a rebuild spent its time: Snakemake benchmark files as a table and plot",
          options={"out": "timings.csv, timings.md, timings.png"}, required=("out",),
          inputs="corpus_tools.evaluation.timings.configure"),
    Stage("info", "corpus_tools.evaluation.info",
          "summarise a Parquet table or MCAP file",
          options={"config": "with --realism: its inventory"}, inputs="corpus_tools.evaluation.info.configure"),
)
_BY_NAME = {s.name: s for s in STAGES}


def stage(name: str) -> Stage | None:
    """The stage called `name`, or None."""
    return _BY_NAME.get(name)


def load(path: str) -> Any:
    """The object a dotted path names (`package.module.attribute`)."""
    module, _, attr = path.rpartition(".")
    return getattr(importlib.import_module(module), attr)


def section_of(cls: type) -> str:
    """The config section whose dataclass is `cls` (its class name if it holds none)."""
    path = f"{cls.__module__}.{cls.__qualname__}"
    return next((key for key, value in SECTIONS.items() if value == path), cls.__name__)


def workflow_configs() -> dict[str, tuple[str, ...]]:
    """The workflow's per-stage config files (pipelines/rules/stage_config.smk) -> the sections each
    holds besides the corpus sections."""
    return {name: sections for s in STAGES for name, sections in s.workflow_configs().items()}
