"""Generate a synthetic Find-task corpus (ELD asks HEL for an object) as ELAN .eaf or Anvil files.

The real corpus is not public, so this stage writes annotation files in the project's raw
convention from a seeded generative model of the interaction (a model of people, not of templates;
docs/ARCHITECTURE.md, "The synthetic generator"). Same seed and configuration, byte-identical files.

    corpus-tools synth --out DIR [--sessions N --seed S | --preset fixture|paper|ood] [--config YAML]

Modules: `config` (SynthConfig, presets), `truth` (Session, Task, Move), `bank` (the phrase banks of
corpus_tools/data/synth/phrases.yaml), `talk` (realisation), `task_state`, `eld`, `hel` (one task:
the shared state and the two speakers' turns), `timing`, `noise` (annotation noise and recognition),
`generate`, `layout` (tiers), `report`, `cli` (this stage). Names are imported on first use, so
importing `config` alone stays light.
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
