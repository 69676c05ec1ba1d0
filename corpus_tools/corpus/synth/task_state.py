"""The shared state of one simulated Find task, over which ELD's and HEL's turns are played.

`TaskState` holds the task (target, scene), what ELD knows and has said, HEL's hypotheses
(`HelBelief`, which can be wrong after mishearing), which HEL act ELD is reacting to (`pending`),
the moves so far and the outcome; its methods are what both sides do alike: say something
(`say`, which annotates the move's referents by the ref-tier rule), move silently, close a
place, and HEL's hearing of an ELD move. `EldTurns` (eld.py) and `HelTurns` (hel.py) are the two
speakers' turn-takers over one state (`TurnTaker`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from difflib import SequenceMatcher
from typing import Any, Mapping

import numpy as np

from corpus_tools.core.config import Inventory
from corpus_tools.core.spec import ACTION_ID
from corpus_tools.corpus.reftier import annotate_referents, intended_referents, target_slots
from corpus_tools.corpus.synth.talk import ROUTINE, Talk
from corpus_tools.corpus.synth.truth import HEL, Act

def confusability(heard: str, other: str) -> float:
    """How easily `heard` is taken for `other`: string similarity of the words, plus a floor."""
    return 0.05 + SequenceMatcher(None, heard, other).ratio()


@dataclass
class HelBelief:
    """HEL's hypotheses (what HEL believes; may be wrong after mishearing)."""

    type_hyp: str | None = None
    attr_hyp: str | None = None
    loc_hyp: str | None = None
    open_loc: str | None = None
    obj: str | None = None
    searched: list[str] = field(default_factory=list)
    rejected: list[str] = field(default_factory=list)
    verified_loc: bool = False
    verified_type: bool = False
    misheard: tuple[str, str] | None = None   # (slot, value HEL heard instead of what ELD said)


class TaskState:
    """One Find task between ELD (knows the goal, maybe not the place) and HEL (a sensible helper).

    HEL acts on what it heard (`h`), which can be wrong; ELD reacts to what
    HEL says and does, from what ELD knows (goal, believed location). `pending`
    names the HEL act ELD is reacting to.
    """

    def __init__(self, talk: Talk, inv: Inventory, scene: Mapping[str, list[str]], target: str,
                 location: str) -> None:
        self.talk, self.cfg, self.inv, self.scene = talk, talk.cfg, inv, scene
        self.attr, self.type = inv.split_object(target)  # type: ignore[misc]
        self.target, self.location = target, location
        self.knows = talk.chance(self.cfg.p_eld_knows)
        self.belief: str | None = location if self.knows else None
        self.stated_loc: str | None = None
        self.excluded: list[str] = []
        self.told_type = self.told_attr = False
        self.dont_know = False
        self.h = HelBelief()
        self.acts: list[Act] = []
        self.pending = "request"
        self.verdict: str | None = None
        self.confirming: tuple[str, str] = ("", "")   # (slot, value) of HEL's pending confirmation
        self.done = self.success = self.misunderstanding = False
        self.wrong_guesses = 0
        self.opening = "neither"

    def say(self, speaker: str, template: str, da: str | None = None, refs: Mapping[str, str] | None = None,
            feats: list[str] | None = None, point: str | None = None, ho: tuple[str, str] | None = None,
            action: str | None = None, effort: float = ROUTINE, overlap: bool = False,
            anaphor: Mapping[str, str] | None = None, **fill: Any) -> Act:
        """Append one move; `refs` are the meant referents, the act keeps the annotated ones (and
        the intent level, with `anaphor`: what a referring word of the move refers to in context).

        Fill values may be callables, evaluated only when the template uses them.
        `effort` scales disfluency (`Talk.finish`); `overlap` starts the move
        during the previous utterance (a backchannel).
        """
        feats = [] if feats is None else feats
        template = self.talk.fill(template)
        values = {k: (v() if callable(v) else v) for k, v in fill.items() if "{" + k + "}" in template}
        text = self.talk.finish(template.format(**values), feats, speaker, effort) if template else None
        gold = annotate_referents(text, refs or {}, point, ho[1] if ho else None, self.inv) if text else {}
        intent = intended_referents(text, refs or {}, anaphor or {}, gold, self.inv) if text else {}
        act = Act(speaker, text, da if text else None, gold, point, ho,
                  ACTION_ID[action] if action else None, tuple(sorted(set(feats))), overlap, intent)
        self.acts.append(act)
        return act

    def last(self, speaker: str | None = None) -> Act | None:
        """The latest utterance (of `speaker`, if given) in this task."""
        return next((a for a in reversed(self.acts) if a.text and speaker in (None, a.speaker)), None)

    def silent(self, speaker: str, action: str | None = None, point: str | None = None,
               ho: tuple[str, str] | None = None) -> None:
        """A move without words: a gesture or an action alone."""
        self.say(speaker, "", point=point, ho=ho, action=action)

    def close(self, loc: str) -> None:
        """A silent close; right after a put-back it is part of the put-back."""
        prev = self.acts[-1] if self.acts else None
        after_put_back = prev is not None and prev.speaker == HEL and prev.ho is not None and prev.ho[0] == "put-back"
        self.silent(HEL, "put_back" if after_put_back else "acknowledge", ho=("close", loc))

    def _mishear(self, refs: Mapping[str, str]) -> dict[str, str]:
        """What HEL takes in: with p_mishear one slot becomes another inventory value."""
        heard = dict(refs)
        keys = [k for k in ("type", "color", "location") if k in heard]
        if not keys or not self.talk.chance(self.cfg.p_mishear):
            return heard
        key = self.talk.uniform(keys)
        pool = {"type": self.inv.types, "color": self.inv.attributes, "location": self.inv.locations}[key]
        others = [v for v in pool if v != heard[key]]
        w = np.array([confusability(heard[key], v) for v in others])
        heard[key] = others[int(self.talk.rng.choice(len(others), p=w / w.sum()))]
        return heard

    def hear(self, refs: Mapping[str, str], point: str | None = None, exact: bool = False) -> None:
        """Update HEL's hypotheses from an ELD move (speech possibly misheard unless `exact`, pointing seen)."""
        heard = dict(refs) if exact else self._mishear(refs)
        shown = target_slots(point, self.inv)
        if all(refs.get(k, v) == v for k, v in shown.items()):   # words that contradict the gesture win
            heard.update(shown)
        h = self.h
        for key in ("type", "color"):
            if key in heard:
                h.misheard = (key, heard[key]) if heard[key] != refs.get(key, heard[key]) else (
                    None if h.misheard is not None and h.misheard[0] == key else h.misheard)
        if "type" in heard:
            h.verified_type = h.verified_type and heard["type"] == h.type_hyp
            h.type_hyp = heard["type"]
        if "color" in heard:
            h.attr_hyp = heard["color"]
        if "location" in heard and heard["location"] != h.loc_hyp:
            h.loc_hyp, h.verified_loc = heard["location"], False

    def candidates(self) -> list[str]:
        """The objects in the open place that fit HEL's hypotheses and were not rejected."""
        h = self.h
        out = []
        for o in self.scene[h.open_loc]:
            attr, type_ = self.inv.split_object(o)  # type: ignore[misc]
            if o not in h.rejected and type_ == h.type_hyp and h.attr_hyp in (None, attr):
                out.append(o)
        return out


class TurnTaker:
    """One speaker's side of a task over the shared `TaskState` (`s`); `t` (the session's `Talk`),
    `cfg`, `inv` and `h` (HEL's hypotheses) are shortcuts to what stays the same object all task."""

    def __init__(self, state: TaskState) -> None:
        self.s = state
        self.t, self.cfg, self.inv, self.h = state.talk, state.cfg, state.inv, state.h
