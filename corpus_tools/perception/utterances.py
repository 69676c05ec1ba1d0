"""ELD's corpus utterances as templates: the words the simulated user says.

`make_template` turns an utterance into a template whose slot words are placeholders (and refuses
one whose words neither say nor point at a gold slot); `UtterancePool` keys the templates by
(dialogue act, slots provided) and realises a clean intent as one of them with the intent's values;
`says_its_slots` is the same test applied to any words for an intent. No model is needed: the
recording and the fidelity report use these without torch; `end_to_end` perceives the words.
docs/ARCHITECTURE.md, "End-to-end perception".
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from corpus_tools.core.config import Inventory
from corpus_tools.core.errors import InputError
from corpus_tools.core.spec import Intent
from corpus_tools.core.tables import read_df
from corpus_tools.corpus.split import load_or_make_split, sessions_of


def plural_forms(noun: str) -> tuple[str, ...]:
    """English plural(s) of a noun, or of a phrase's last word ("shelf" -> shelfs, shelves)."""
    head, _, last = noun.rpartition(" ")
    prefix = f"{head} " if head else ""
    if last.endswith(("s", "x", "z", "ch", "sh")):
        forms = [last + "es"]
    elif last.endswith("y") and last[-2:-1] not in tuple("aeiou"):
        forms = [last[:-1] + "ies"]
    elif last.endswith("fe"):
        forms = [last + "s", last[:-2] + "ves"]
    elif last.endswith("f"):
        forms = [last + "s", last[:-1] + "ves"]
    else:
        forms = [last + "s"]
    return tuple(prefix + f for f in forms)


SLOTS = ("type", "attribute", "location")
_MARKER = re.compile(r"\{(type|attribute|location)(?::(syn|pl|synpl))?\}")


def _cell(value: object) -> str | None:
    return value if isinstance(value, str) and value.strip() else None


@dataclass(frozen=True)
class Template:
    """One corpus utterance with placeholders `{slot}` / `{slot:syn}` / `{slot:pl}` / `{slot:synpl}`.

    `deictic` names the slots the words leave to pointing ("location", "object").
    """

    text: str
    da: str
    slots: tuple[bool, bool, bool]
    deictic: frozenset[str]
    source_row: int


def _surface_forms(value: str, slot: str, inventory: Inventory) -> list[tuple[str, str]]:
    """(surface word, placeholder kind) for a slot value: inventory word, synonyms, plurals."""
    forms = [(value, "")] + [(s, "syn") for s in inventory.synonyms.get(value, ())]
    if slot != "attribute":
        forms += [(p, "pl" if kind == "" else "synpl") for word, kind in list(forms) for p in plural_forms(word)]
    return sorted(forms, key=lambda f: -len(f[0]))


def _supplied(point: str | None, inventory: Inventory) -> frozenset[str]:
    """What a pointing target can stand for: a location, or an object (type and attribute)."""
    if point is None:
        return frozenset()
    return frozenset({"location"} if point in inventory.locations else {"object"})


def make_template(text: str, da: str, refs: dict[str, str | None], point: str | None, inventory: Inventory,
                  source_row: int) -> Template | None:
    """The template of one utterance, or None when a gold slot is neither said nor pointed at."""
    out = text
    deictic: set[str] = set()
    pointed = _supplied(point, inventory)
    for slot in SLOTS:
        value = refs[slot]
        if value is None:
            continue
        found = False
        for word, kind in _surface_forms(value, slot, inventory):
            pattern = re.compile(rf"(?<![\w{{]){re.escape(word)}(?![\w}}])", re.IGNORECASE)
            marker = "{" + slot + (f":{kind}" if kind else "") + "}"
            out, n = pattern.subn(marker, out)
            found |= n > 0
        if not found:
            need = "location" if slot == "location" else "object"
            if need not in pointed:
                return None
            deictic.add(need)
    slots = tuple(refs[s] is not None for s in SLOTS)
    return Template(out, da, slots, frozenset(deictic), source_row)  # type: ignore[arg-type]


def says_its_slots(text: str, intent: Intent, inventory: Inventory) -> bool:
    """Whether the words say (or the pointing gives) every slot the intent carries: the test a
    corpus utterance passes to become a template, applied to any words for an intent."""
    refs = {s: getattr(intent, s) for s in SLOTS}
    return make_template(text, intent.da or "", refs, intent.point_target, inventory, -1) is not None


class UtterancePool:
    """ELD's corpus utterances as templates keyed by (DA, slots provided); docs/ARCHITECTURE.md,
    "End-to-end perception"."""

    def __init__(self, templates: Sequence[Template], inventory: Inventory | None = None,
                 n_dropped: int = 0) -> None:
        self.inventory = inventory or Inventory()
        self.templates = tuple(templates)
        self.n_dropped = n_dropped
        self.n_fallbacks = 0
        self._by_key: dict[tuple[str, tuple[bool, ...]], list[int]] = {}
        for i, t in enumerate(self.templates):
            self._by_key.setdefault((t.da, t.slots), []).append(i)
        self._choices: dict[tuple, tuple[int, ...]] = {}

    @classmethod
    def from_moves(cls, moves: pd.DataFrame, inventory: Inventory | None = None,
                   speaker: str = "ELD", sessions: set[str] | None = None) -> UtterancePool:
        """Templates from the `speaker`'s moves with text and a DA (gold slots from `ref_*`).

        `sessions` restricts the pool to those sessions: the pipeline passes the session
        split's held-out test sessions, so end-to-end perception is measured on words that
        never fitted the classifier or the extractor."""
        inv = inventory or Inventory()
        if sessions is not None:
            moves = moves[moves["session_id"].astype(str).isin(sessions)]
        missing = [c for c in ("speaker", "text", "da", "point_target", "ref_type", "ref_attribute",
                               "ref_location", "ref_object") if c not in moves.columns]
        if missing:
            raise InputError("moves table", f"lacks columns {missing}")
        templates, dropped = [], 0
        mine = (moves["speaker"] == speaker).to_numpy()
        for pos, rec in zip(np.flatnonzero(mine).tolist(), moves[mine].to_dict("records")):
            text, da = _cell(rec["text"]), _cell(rec["da"])
            if text is None or da is None:
                continue
            refs = {s: _cell(rec[f"ref_{s}"]) for s in SLOTS}
            obj = _cell(rec["ref_object"])
            parts = inv.split_object(obj) if obj else None
            if parts is not None:
                refs["attribute"], refs["type"] = refs["attribute"] or parts[0], refs["type"] or parts[1]
            template = make_template(text, da, refs, _cell(rec["point_target"]), inv, pos)
            if template is None:
                dropped += 1
            else:
                templates.append(template)
        if not templates:
            raise InputError("moves table", f"no {speaker} utterance with a dialogue act to build a pool from")
        return cls(templates, inv, dropped)

    @classmethod
    def held_out(cls, tables: str | Path, inventory: Inventory | None = None,
                 splits: str | Path | None = None) -> UtterancePool:
        """The pool of the held-out test sessions of the session split (`splits`, else the default
        split of the tables' sessions) of the moves table in the folder `tables`: words that never
        fitted the classifier, the extractor or the simulator."""
        moves = read_df(Path(tables) / "moves.parquet", "moves")
        split = load_or_make_split(None if splits is None else Path(splits),
                                   moves["session_id"].astype(str).unique().tolist(), tables)
        return cls.from_moves(moves, inventory, sessions=sessions_of(split, "test"))

    def __len__(self) -> int:
        return len(self.templates)

    # ------------------------------------------------------------------ choosing and filling
    def _fits(self, t: Template, intent: Intent) -> bool:
        """A template's deictic slots must be pointed at, at the intent's own values."""
        point = intent.point_target
        if "location" in t.deictic and (point is None or point != intent.location):
            return False
        if "object" in t.deictic:
            parts = self.inventory.split_object(point or "")
            if parts is None or intent.attribute not in (None, parts[0]) or intent.type not in (None, parts[1]):
                return False
        return True

    def candidates(self, intent: Intent) -> tuple[int, ...]:
        """Template indices for the intent: those of its (DA, slots), else of the same DA with the
        largest subsets of the slots (all patterns of that size); deictic templates only when they fit."""
        want = tuple(getattr(intent, s) is not None for s in SLOTS)
        key = (intent.da, want, intent.point_target, intent.location, intent.type, intent.attribute)
        if key not in self._choices:
            subsets = [p for (da, p) in self._by_key if da == intent.da and all(w or not h for w, h in zip(want, p))]
            found: tuple[int, ...] = ()
            for size in sorted({sum(p) for p in subsets}, reverse=True):  # every pattern of the largest size
                found = tuple(i for p in sorted(subsets) if sum(p) == size for i in self._by_key[(intent.da, p)]
                              if self._fits(self.templates[i], intent))
                if found:
                    break
            self._choices[key] = found
        return self._choices[key]

    def _fill(self, template: Template, intent: Intent, rng: np.random.Generator) -> str:
        def value(m: re.Match) -> str:
            slot, kind = m.group(1), m.group(2) or ""
            word = getattr(intent, slot)
            if word is None:  # a slot this intent does not say
                return m.group(0)
            if kind in ("syn", "synpl"):
                syns = self.inventory.synonyms.get(word, ())
                word = syns[int(rng.integers(len(syns)))] if syns else word
            return plural_forms(word)[-1] if kind in ("pl", "synpl") else word

        return _MARKER.sub(value, template.text)

    def realise_text(self, intent: Intent, rng: np.random.Generator) -> str:
        """A corpus-like utterance for a clean intent ("" for silence)."""
        if intent.da is None:
            return ""
        found = self.candidates(intent)
        if not found:
            self.n_fallbacks += 1
            return " ".join(v for v in (intent.attribute, intent.type, intent.location) if v)
        return self._fill(self.templates[found[int(rng.integers(len(found)))]], intent, rng)
