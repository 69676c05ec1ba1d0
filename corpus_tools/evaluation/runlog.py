"""What an evaluation run records (`RunLog`) and the rollout observer that records it (`RunLogger`).

Below both `evaluate` (which plays and scores runs) and `study` (which turns simulated
subjects' runs into trial rows), so that neither imports the other.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from corpus_tools.core.spec import IntentCodes
from corpus_tools.dialogue.features import ObservationLayout
from corpus_tools.env.noise import NoiseTally
from corpus_tools.env.rollout import EpisodeTally, Observer, Step

if TYPE_CHECKING:
    from corpus_tools.policy.policies import CorpusExpert


@dataclass
class RunLog:
    """What one run recorded: per HEL response (eligible, input perceived correctly, illegal),
    per episode (success, turns, return), the noise tally and the observation keys HEL acted on
    with their counts (`CorpusExpert.keys`; empty where the caller did not ask for them)."""

    eligible: np.ndarray
    agree: np.ndarray
    perceived_ok: np.ndarray
    illegal: np.ndarray
    actions: np.ndarray
    success: np.ndarray
    turns: np.ndarray
    reward: np.ndarray
    errors: dict[str, int]
    keys: dict[int, int]
    tally: NoiseTally = field(default_factory=NoiseTally)


#: The counts behind da_error_rate and slot_error_rate (`perception_error_counts`), in order.
ERROR_COUNTS = ("speech", "da", "acts", "slots")


def perception_error_counts(clean: IntentCodes, perceived: IntentCodes, group: np.ndarray,
                            n_groups: int) -> np.ndarray:
    """Per group of acts (`group`: each act's group index), int [n_groups, 4] with the columns
    ERROR_COUNTS: speech acts, those whose DA changed, acts, those whose speech slots (type,
    attribute, location, object) changed."""
    slots = np.zeros(len(clean.da), bool)
    for c, p in zip(clean[1:5], perceived[1:5], strict=True):
        slots |= c != p
    speech = clean.da >= 0
    flags = (speech, speech & (clean.da != perceived.da), np.ones(len(clean.da), bool), slots)
    return np.stack([np.bincount(group[f], minlength=n_groups) for f in flags], axis=1)


def _rows_of(codes: IntentCodes, rows: np.ndarray) -> IntentCodes:
    return IntentCodes(*(x[rows] for x in codes))


class RunLogger(Observer):
    """Scores every HEL response of runs played together in one env without autoreset, run g in
    the slots bounds[g] .. bounds[g + 1] - 1: eligibility and expert agreement on the clean input
    (the belief `info["clean_state"]` with the clean act, `CorpusExpert.eligible_at`), whether the
    input was perceived correctly, illegal actions, the measured perception errors of every ELD
    act (the reset's openings, then every answer) and, with `observation_keys`, the keys of the
    observations acted on."""

    def __init__(self, expert: CorpusExpert, bounds: Sequence[int], layout: ObservationLayout, eligible_share: float,
                 observation_keys: bool = True) -> None:
        self.expert, self.layout, self.eligible_share = expert, layout, eligible_share
        self.observation_keys = observation_keys
        self.starts = np.asarray(bounds, np.int64)
        self.n_runs = len(self.starts) - 1
        self.group = np.repeat(np.arange(self.n_runs), np.diff(self.starts))
        self.tally = EpisodeTally(int(self.starts[-1]))
        self.logs: dict[str, list[np.ndarray]] = {k: [] for k in ("eligible", "agree", "ok", "illegal", "actions",
                                                                  "keys", "group")}
        self.errors = np.zeros((self.n_runs, len(ERROR_COUNTS)), np.int64)

    def on_reset(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        self.errors += perception_error_counts(info["clean"], info["perceived"], self.group, self.n_runs)

    def on_step(self, step: Step) -> None:
        rows, info, expert, logs = step.rows, step.info, self.expert, self.logs
        clean, perceived = _rows_of(info["clean"], rows), _rows_of(info["perceived"], rows)
        clean_keys = expert.keys(self.layout.encode_batch(info["clean_state"][rows], clean))
        a = step.actions[rows]
        logs["eligible"].append(expert.eligible_at(clean_keys, self.eligible_share)[np.arange(len(rows)), a])
        logs["agree"].append(a == expert.table[clean_keys])
        logs["ok"].append(np.all([c == p for c, p in zip(clean, perceived, strict=True)], axis=0))
        logs["actions"].append(a)
        if self.observation_keys:
            logs["keys"].append(expert.keys(step.obs[rows]))
        logs["group"].append(self.group[rows])
        logs["illegal"].append(step.next_info["illegal"][rows])
        self.tally.on_step(step)
        responding = rows[~step.terminated[rows]]
        self.errors += perception_error_counts(_rows_of(step.next_info["clean"], responding),
                                               _rows_of(step.next_info["perceived"], responding),
                                               self.group[responding], self.n_runs)

    def run_logs(self, tallies: Sequence[NoiseTally]) -> list[RunLog]:
        """One RunLog per run (each run's responses in step order), with its perception's noise tally."""
        cat = {k: np.concatenate(v) if v else np.zeros(0, np.int64) for k, v in self.logs.items()}
        order = np.argsort(cat["group"], kind="stable")
        bounds = np.searchsorted(cat["group"][order], np.arange(self.n_runs + 1)).tolist()
        out = []
        for g in range(self.n_runs):
            part = {k: v[order[bounds[g]:bounds[g + 1]]] for k, v in cat.items()
                    if k != "keys" or self.observation_keys}
            seen, counts = np.unique(part.get("keys", np.zeros(0, np.int64)), return_counts=True)
            slots = slice(int(self.starts[g]), int(self.starts[g + 1]))
            out.append(RunLog(part["eligible"].astype(bool), part["agree"].astype(bool), part["ok"].astype(bool),
                              part["illegal"].astype(bool), part["actions"], self.tally.success[slots].copy(),
                              self.tally.turns[slots].copy(), self.tally.reward[slots].copy(),
                              dict(zip(ERROR_COUNTS, self.errors[g].tolist(), strict=True)),
                              dict(zip(seen.tolist(), counts.tolist(), strict=True)), tallies[g]))
        return out
