"""Generate a synthetic Find-task corpus (ELD asks HEL for an object) as ELAN .eaf files.

The real corpus is not public, so this stage writes annotation files in the
project's raw convention (tiers `{speaker}-utt/-da/-ref/-point/-ho` and
`task`) from a seeded generative model of the interaction. It is a model of
people, not of templates: ELD may know where the object is or only guess
(wrong guesses get corrected after HEL looks), either side may take the
initiative, HEL mishears or guesses a colour and gets corrected (after a
failed search for a misheard word it asks to confirm a confusable one), words vary
(synonyms, fillers, false starts, repairs, ellipsis, deixis with pointing),
and the same words carry different dialogue acts in different contexts, with
a configurable rate of annotation noise. The wording is realised from a small
grammar (`expand`: alternatives and optional parts) with a long tail: each
session's speakers have an `Idiolect` (verbosity, fillers, discourse markers,
preferred phrasings, how they address each other), ELD adds reasons,
narratives and off-task remarks, both sides repair what they did not hear,
descriptors and sub-locations outside the inventory appear ("the big tea mug",
"the top drawer"), and disfluency clusters where ELD searches her memory or
corrects. The acts of ambiguous forms follow the context (docs/ANNOTATION.md,
"Spoken-interaction conventions"), and annotation noise is higher for short and
long turns. The `{speaker}-utt` tier holds recogniser-like output (`recognise`:
confusable words substituted at `p_asr_error`), the clean transcript is kept in
`{speaker}-utt-clean`. The `{speaker}-ref` tier follows the annotation rule of
`corpus_tools.corpus.reftier` (explicit referents `key=value`, those resolved from the
context `key~value`). Each session draws from numpy Generators seeded from (seed,
session index), so the same seed and configuration give byte-identical files. Besides
the files the stage writes `synth_report.json` with the corpus statistics the design
calibrates against; `generate_corpus` returns the ground truth in memory for tests.

    corpus-tools synth --out DIR [--sessions N --seed S | --preset fixture|paper|ood] [--config YAML]

The package: `config` (SynthConfig, presets), `truth` (Session, Task, Move), `bank` (the phrase
banks of corpus_tools/data/synth/phrases.yaml), `talk` (realisation), `task_state`, `eld`, `hel`
(one task: the shared state and the two speakers' turns), `timing`, `noise` (annotation noise and
recognition), `generate` (sessions and the corpus), `layout` (tiers), `report`, `cli` (this stage).
Names are imported from their module on first use, so importing `config` alone stays light.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from corpus_tools.corpus.synth.cli import FORMATS, configure, resolve_config, run, write_corpus
    from corpus_tools.corpus.synth.config import DEFAULT_SEED, PRESETS, SynthConfig, synth_config_from_dict
    from corpus_tools.corpus.synth.generate import check_inventory, generate_corpus
    from corpus_tools.corpus.synth.layout import AUTHOR, LINGUISTIC_TYPES, clean_tier_name, session_document
    from corpus_tools.corpus.synth.noise import DA_NEIGHBOURS
    from corpus_tools.corpus.synth.report import corpus_report, phenomena
    from corpus_tools.corpus.synth.talk import Idiolect, expand
    from corpus_tools.corpus.synth.task_state import confusability
    from corpus_tools.corpus.synth.truth import ELD, HEL, Move, Session, Task

#: Public name -> the submodule that defines it.
_EXPORTS: dict[str, str] = {
    **dict.fromkeys(("FORMATS", "configure", "resolve_config", "run", "write_corpus"), "cli"),
    **dict.fromkeys(("DEFAULT_SEED", "PRESETS", "SynthConfig", "synth_config_from_dict"), "config"),
    **dict.fromkeys(("check_inventory", "generate_corpus"), "generate"),
    **dict.fromkeys(("AUTHOR", "LINGUISTIC_TYPES", "clean_tier_name", "session_document"), "layout"),
    "DA_NEIGHBOURS": "noise",
    **dict.fromkeys(("corpus_report", "phenomena"), "report"),
    **dict.fromkeys(("Idiolect", "expand"), "talk"),
    "confusability": "task_state",
    **dict.fromkeys(("ELD", "HEL", "Move", "Session", "Task"), "truth"),
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    """A public name, imported from its submodule on first use (PEP 562)."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})
