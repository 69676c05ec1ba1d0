"""What the generator produces: the ground truth of a synthetic corpus (sessions, tasks, moves).

`Act` is a move as the task simulation plays it (who does what); `Clock.place` (timing.py)
lays it out in time as a `Move`, the annotation of the corpus with what the generator meant.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

from corpus_tools.core.config import SPEAKERS
from corpus_tools.corpus.reftier import format_ref

ELD, HEL = SPEAKERS


@dataclass
class Act:
    """A move before timing: who does what."""

    speaker: str
    text: str | None = None
    da: str | None = None
    refs: dict[str, str] = field(default_factory=dict)
    point: str | None = None
    ho: tuple[str, str] | None = None
    hel_action: int | None = None
    features: tuple[str, ...] = ()
    overlap: bool = False
    intent: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Move:
    """One move: an utterance of one speaker with the gestures/actions overlapping it, or a lone gesture.

    `da` is the annotated label (after annotation noise), `da_clean` the label
    the generator meant. `refs` are the gold referents (reftier.REF_KEYS, by the annotation rule),
    `intent` the intent-level ones (`refs` plus those resolved from the context),
    `hel_action` the spec.HEL_ACTIONS id a HEL move was generated as.
    """

    speaker: str
    start_ms: int
    end_ms: int
    text: str | None = None
    da: str | None = None
    da_clean: str | None = None
    refs: Mapping[str, str] = field(default_factory=dict)
    point: str | None = None
    ho_action: str | None = None
    ho_target: str | None = None
    utt_span: tuple[int, int] | None = None
    point_span: tuple[int, int] | None = None
    ho_span: tuple[int, int] | None = None
    hel_action: int | None = None
    features: tuple[str, ...] = ()
    text_clean: str | None = None
    intent: Mapping[str, str] = field(default_factory=dict)

    @property
    def ref_value(self) -> str | None:
        """The `{speaker}-ref` annotation value (`key=value` explicit, `key~value` resolved from the
        context), or None when the utterance refers to nothing."""
        return format_ref(self.refs, self.intent)

    @property
    def ho_value(self) -> str | None:
        return f"{self.ho_action} {self.ho_target}" if self.ho_action else None


@dataclass(frozen=True)
class Task:
    """One Find episode and what happened in it."""

    task_id: int
    target_object: str
    target_type: str
    target_attribute: str
    target_location: str
    start_ms: int
    end_ms: int
    success: bool
    moves: tuple[Move, ...]
    eld_knows_location: bool
    opening: str               # type_only | location_only | both | neither
    misunderstanding: bool     # HEL acted on a wrong hypothesis and ELD corrected it
    wrong_guesses: int         # places ELD named that turned out wrong

    @property
    def value(self) -> str:
        return f"find {self.target_object} at {self.target_location}"


@dataclass(frozen=True)
class Session:
    """One recording session: a scene (objects per location) and its tasks."""

    session_id: str
    seed: int
    date: str
    scene: Mapping[str, tuple[str, ...]]
    tasks: tuple[Task, ...]

    @property
    def moves(self) -> tuple[Move, ...]:
        return tuple(m for t in self.tasks for m in t.moves)
