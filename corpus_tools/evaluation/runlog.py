"""What an evaluation run records (`RunLog`) and the rollout observer that records it (`RunLogger`).

Below both `evaluate` (which plays and scores runs) and `study` (which turns simulated
subjects' runs into trial rows), so that neither imports the other.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from corpus_tools.core.spec import ACTION_ID, IntentCodes, Var
from corpus_tools.dialogue.features import ObservationLayout
from corpus_tools.env.find_task import REFERENT_KIND, REFERS_LOCATION, REFERS_OBJECT
from corpus_tools.env.noise import NoiseTally
from corpus_tools.env.rollout import EpisodeTally, Observer, Step

if TYPE_CHECKING:
    from corpus_tools.policy.policies import CorpusExpert

#: What follows a rejected object or location as a repair: a new question or a search.
REPAIR_ACTIONS = tuple(ACTION_ID[a] for a in ("ask_object", "ask_location", "verify_type", "verify_location",
                                               "search_location"))


@dataclass(frozen=True)
class Reference:
    """What HEL's responses are scored against, on the clean input: `expert` (the corpus expert
    fitted on the train and val sessions) for the strict agreement with its decision, `heldout`
    (counts of the corpus helpers of the held-out test sessions, fitted like the expert) for the
    eligible sets: the actions those helpers took in the key with at least `min_share` of its
    counts, at the first back-off level with evidence (`CorpusExpert.eligible_at`); a key with
    no evidence at any level is unscored. Neither the evaluated policy's nor the expert's action
    is added to a set."""

    expert: CorpusExpert
    heldout: CorpusExpert
    min_share: float = 0.2

    def score(self, keys: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(eligible, scored, full_key) [B] bool of `actions` in the key codes `keys`: whether the
        action is in the key's held-out eligible set, whether the key has held-out evidence at
        some level, whether at the full key."""
        scored, full_key = self.heldout.evidence_at(keys)
        return self.heldout.eligible_at(keys, self.min_share)[np.arange(len(keys)), actions], scored, full_key


@dataclass
class RunLog:
    """What one run recorded. Per HEL response: eligible (False where unscored), scored (the clean
    key has held-out evidence), full_key (at the full key), agree (the expert's action), input
    perceived correctly, illegal, the action. Per episode: success, turns, return, wrong
    hand-overs (refused ones). The repairs (`repairs`: rejections HEL had a turn to answer, and
    those answered by a question or search), the noise tally and the observation keys HEL acted
    on with their counts (`CorpusExpert.keys`; empty where the caller did not ask for them)."""

    eligible: np.ndarray
    scored: np.ndarray
    full_key: np.ndarray
    agree: np.ndarray
    perceived_ok: np.ndarray
    illegal: np.ndarray
    actions: np.ndarray
    success: np.ndarray
    turns: np.ndarray
    reward: np.ndarray
    wrong_handovers: np.ndarray
    repairs: tuple[int, int]
    errors: dict[str, int]
    keys: dict[int, int]
    tally: NoiseTally = field(default_factory=NoiseTally)
    #: per HEL response: the perception confidence bucket of the observation it acted on (-1 none)
    confidence: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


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
    (the belief `info["clean_state"]` with the clean act, `Reference.score`), whether the input was
    perceived correctly, illegal actions, wrong hand-overs, repairs, the measured perception errors
    of every ELD act (the reset's openings, then every answer) and, with `observation_keys`, the
    keys of the observations acted on.

    A rejection: HEL's action (as executed) showed or handed over an object, or searched or
    verified a location, and after ELD's answer the clean belief holds that object or location
    as MISMATCH; it is repaired when HEL's next action other than put_back asks or searches
    (`REPAIR_ACTIONS`). Rejections the dialogue leaves no turn to answer are not counted."""

    def __init__(self, reference: Reference, bounds: Sequence[int], layout: ObservationLayout,
                 observation_keys: bool = True) -> None:
        self.reference, self.layout = reference, layout
        self.observation_keys = observation_keys
        self.starts = np.asarray(bounds, np.int64)
        self.n_runs = len(self.starts) - 1
        n = int(self.starts[-1])
        self.group = np.repeat(np.arange(self.n_runs), np.diff(self.starts))
        self.tally = EpisodeTally(n)
        self.logs: dict[str, list[np.ndarray]] = {k: [] for k in ("eligible", "scored", "full_key", "agree", "ok",
                                                                  "illegal", "actions", "keys", "group",
                                                                  "confidence")}
        self.errors = np.zeros((self.n_runs, len(ERROR_COUNTS)), np.int64)
        self.wrong_handovers = np.zeros(n, np.int64)
        self.pending = np.zeros(n, bool)  # a rejection waits for HEL's answer
        self.repairs = np.zeros((self.n_runs, 2), np.int64)  # rejections answered, repaired

    def on_reset(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        self.errors += perception_error_counts(info["clean"], info["perceived"], self.group, self.n_runs)

    def on_step(self, step: Step) -> None:
        rows, info, nxt, logs = step.rows, step.info, step.next_info, self.logs
        clean, perceived = _rows_of(info["clean"], rows), _rows_of(info["perceived"], rows)
        clean_keys = self.reference.expert.keys(self.layout.encode_batch(info["clean_state"][rows], clean))
        a = step.actions[rows]
        for key, value in zip(("eligible", "scored", "full_key"), self.reference.score(clean_keys, a), strict=True):
            logs[key].append(value)
        logs["agree"].append(a == self.reference.expert.table[clean_keys])
        logs["ok"].append(np.all([c == p for c, p in zip(clean, perceived, strict=True)], axis=0))
        logs["actions"].append(a)
        logs["confidence"].append(self.layout.confidence_bucket(step.obs[rows]))
        if self.observation_keys:
            logs["keys"].append(self.reference.expert.keys(step.obs[rows]))
        logs["group"].append(self.group[rows])
        logs["illegal"].append(nxt["illegal"][rows])
        self.tally.on_step(step)
        self._dialogue_events(step)
        responding = rows[~step.terminated[rows]]
        self.errors += perception_error_counts(_rows_of(nxt["clean"], responding),
                                               _rows_of(nxt["perceived"], responding),
                                               self.group[responding], self.n_runs)

    def _dialogue_events(self, step: Step) -> None:
        """Wrong hand-overs and repairs of one step (the class docstring's definitions)."""
        rows, nxt = step.rows, step.next_info
        done = nxt["hel_action"][rows]  # what HEL's action did (illegal ones acknowledge)
        goes_on = ~step.terminated[rows] & ~step.truncated[rows]
        self.wrong_handovers[rows] += (done == ACTION_ID["hand_over"]) & ~step.terminated[rows]
        answered = self.pending[rows] & (done != ACTION_ID["put_back"])
        group = self.group[rows]
        np.add.at(self.repairs, (group[answered], 0), 1)
        np.add.at(self.repairs, (group[answered & np.isin(done, REPAIR_ACTIONS)], 1), 1)
        kind, after = REFERENT_KIND[done], nxt["clean_state"][rows]
        rejected = (((kind == REFERS_OBJECT) & (after[:, 2] == Var.MISMATCH))
                    | ((kind == REFERS_LOCATION) & (after[:, 1] == Var.MISMATCH)))
        self.pending[rows] = (self.pending[rows] & ~answered) | rejected
        self.pending[rows[~goes_on]] = False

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
            flags = {k: part[k].astype(bool) for k in ("eligible", "scored", "full_key", "agree", "ok", "illegal")}
            out.append(RunLog(flags["eligible"], flags["scored"], flags["full_key"], flags["agree"], flags["ok"],
                              flags["illegal"], part["actions"], self.tally.success[slots].copy(),
                              self.tally.turns[slots].copy(), self.tally.reward[slots].copy(),
                              self.wrong_handovers[slots].copy(), (int(self.repairs[g, 0]), int(self.repairs[g, 1])),
                              dict(zip(ERROR_COUNTS, self.errors[g].tolist(), strict=True)),
                              dict(zip(seen.tolist(), counts.tolist(), strict=True)), tallies[g],
                              part["confidence"]))
        return out
