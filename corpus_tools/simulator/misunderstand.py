"""Synthetic misunderstandings: counterfactual training rows for the user simulator.

A corpus holds few turns where HEL refers to the wrong thing, so a simulator cloned from it hardly
knows how ELD reacts to one. `synthesize` flips corpus contexts where HEL's referent matched ELD's
side to a mismatch and gives each the reaction of a real mismatch row after the same HEL action,
drawn from the corpus (docs/ARCHITECTURE.md, "simulator"). A corpus whose helpers never hand over
an object the person does not want (the synthetic ones: a hand-over ends the task) has no refused
hand-over at all; its stand-in is a rejected show (`STAND_IN`), so that the simulated ELD refuses a
wrong hand-over the way it rejects a wrong object shown to it, and HEL hears the refusal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from corpus_tools.core.spec import ACTION_NAMES
from corpus_tools.dialogue.belief import (
    HAND_OVER,
    REF_MATCH,
    REF_MISMATCH,
    SEARCH_LOCATION,
    VERIFY_LOCATION,
    VERIFY_OBJECT,
    VERIFY_TYPE,
)
from corpus_tools.dialogue.features import FeatureLayout

#: Head-target columns of a replay row (what a reaction consists of).
TARGET_COLUMNS = ("y_da", "y_type", "y_attribute", "y_location", "y_point", "y_ho")
#: HEL actions whose referent is a hypothesis about ELD's goal -> the state variable (O_T=0, L=1, O=2).
REFERENT_VAR: dict[int, int] = {VERIFY_TYPE: 0, VERIFY_LOCATION: 1, SEARCH_LOCATION: 1, VERIFY_OBJECT: 2,
                                HAND_OVER: 2}
DEFAULT_ACTS: tuple[int, ...] = tuple(REFERENT_VAR)
#: An act without corpus rows of its own (matching contexts or mismatch reactions) borrows them from
#: its stand-in: a refused hand-over is answered as a rejected show of the same object.
STAND_IN: dict[int, int] = {HAND_OVER: VERIFY_OBJECT}


@dataclass(frozen=True)
class Augmentation:
    """The synthetic rows (replay columns `session_id, task_id, turn, features, y_*`, plus
    `source_row` and `reaction_row`: the positional rows of the input they came from) and counts."""

    rows: pd.DataFrame
    counts: dict[str, Any]


def context_codes(features: np.ndarray, layout: FeatureLayout) -> tuple[np.ndarray, np.ndarray]:
    """(HEL's last action code, referent-match code) of every context row."""
    sl = layout.slices
    return features[:, sl["hel_last"]].argmax(1), features[:, sl["ref"]].argmax(1)


def flip_to_mismatch(features: np.ndarray, act: int, layout: FeatureLayout) -> np.ndarray:
    """A copy of one context vector in which HEL's last action is `act` and its referent
    mismatches ELD's side."""
    if act not in REFERENT_VAR:
        raise ValueError(f"HEL action {act} has no referent to misunderstand")
    out = features.copy()
    hel = out[layout.slices["hel_last"]]
    hel[:] = 0.0
    hel[act] = 1.0
    ref = out[layout.slices["ref"]]
    ref[:] = 0.0
    ref[REF_MISMATCH] = 1.0
    return out


def synthesize(rows: pd.DataFrame, layout: FeatureLayout, ratio: float, rng: np.random.Generator,
               acts: tuple[int, ...] = DEFAULT_ACTS) -> Augmentation:
    """Counterfactual misunderstanding rows for the replay rows `rows` (docs/ARCHITECTURE.md, "simulator")."""
    if ratio < 0:
        raise ValueError(f"misunderstanding ratio must be >= 0, got {ratio}")
    unknown = [a for a in acts if a not in REFERENT_VAR]
    if unknown:
        raise ValueError(f"HEL actions {unknown} have no referent to misunderstand")
    feats = np.stack(rows["features"].to_numpy()) if len(rows) else np.zeros((0, layout.size), np.float32)
    hel, ref = context_codes(feats, layout)
    per_act: dict[str, dict[str, Any]] = {}
    contexts, as_act, pools = [], [], {}
    for act in acts:
        matching = np.flatnonzero((hel == act) & (ref == REF_MATCH))
        reactions = np.flatnonzero((hel == act) & (ref == REF_MISMATCH))
        stand_in = STAND_IN.get(act)
        borrowed = stand_in is not None and not (len(matching) and len(reactions))
        if borrowed:
            matching = np.flatnonzero((hel == stand_in) & (ref == REF_MATCH))
            reactions = np.flatnonzero((hel == stand_in) & (ref == REF_MISMATCH))
        per_act[ACTION_NAMES[act]] = {"matching": len(matching), "mismatch_reactions": len(reactions), "added": 0,
                                      **({"stand_in": ACTION_NAMES[stand_in]} if borrowed else {})}
        if len(matching) and len(reactions):
            contexts.append(matching)
            as_act.append(np.full(len(matching), act))
            pools[act] = reactions
    eligible = np.concatenate(contexts) if contexts else np.zeros(0, np.int64)
    acts_of = np.concatenate(as_act) if as_act else np.zeros(0, np.int64)
    n_add = int(round(ratio * len(eligible)))
    picks = np.sort(rng.choice(len(eligible), size=n_add, replace=n_add > len(eligible))) if n_add else eligible[:0]
    out_rows = []
    for pick in picks.tolist():
        src, act = int(eligible[pick]), int(acts_of[pick])
        reaction = int(pools[act][rng.integers(len(pools[act]))])
        per_act[ACTION_NAMES[act]]["added"] += 1
        base = rows.iloc[src]
        react = rows.iloc[reaction]
        out_rows.append({"session_id": base["session_id"], "task_id": base["task_id"], "turn": base["turn"],
                         "features": flip_to_mismatch(feats[src], act, layout),
                         **{c: react[c] for c in TARGET_COLUMNS}, "source_row": src, "reaction_row": reaction})
    columns = ["session_id", "task_id", "turn", "features", *TARGET_COLUMNS, "source_row", "reaction_row"]
    synthetic = pd.DataFrame(out_rows, columns=columns)
    counts = {"ratio": ratio, "eligible_contexts": len(eligible), "added": n_add,
              "acts": [ACTION_NAMES[a] for a in acts], "per_act": per_act}
    return Augmentation(synthetic, counts)
