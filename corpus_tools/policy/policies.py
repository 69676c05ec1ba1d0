"""HEL policies over environment observations: random, hand-written rules, corpus expert, Q-network.

Every policy has `name` and `act(obs [B, obs_dim], mask [B, n_actions], rng) -> [B] int`, `obs`
being `dialogue.features.ObservationLayout`'s encoding and `mask` the environment's `action_mask`.
`load_policy("random" | "rule" | "exhaustive" | "expert:PATH" | "qnet:PATH")` builds one from a spec;
`evaluate_together` plays the greedy evaluations of many networks in one env. The policies:
docs/ARCHITECTURE.md, "policy".
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pandas as pd

from corpus_tools.core.config import Inventory
from corpus_tools.core.errors import InputError
from corpus_tools.core.spec import ACTION_ID, N_ACTIONS, Var
from corpus_tools.core.tables import atomic_write_text, read_tables
from corpus_tools.corpus.split import load_or_make_split, sessions_of
from corpus_tools.dialogue.features import ObservationLayout
from corpus_tools.dialogue.replay import replay_corpus
from corpus_tools.env.find_task import LEGAL, BatchedFindTaskEnv, EnvConfig
from corpus_tools.dialogue.features import ObsCodec, ObsFields
from corpus_tools.env.rollout import Actor, EpisodeTally, rollout
from corpus_tools.policy.history import resolve_init
from corpus_tools.policy.qnet import QNetwork
from corpus_tools.simulator.usermodel import UserPolicy

A = ACTION_ID
#: Back-off levels of CorpusExpert, in the order they are tried.
EXPERT_LEVELS = ("full", "state_da", "state", "rule")
EXPERT_FORMAT = "corpus_tools.CorpusExpert/1"
#: legal(action | state) as [27 states, 9 actions]; state index = 9*O_T + 3*L + O.
LEGAL_BY_STATE = LEGAL.reshape(N_ACTIONS, 27).T.copy()


class Policy(Protocol):
    """What the trainers and the evaluation call."""

    name: str

    def act(self, obs: np.ndarray, mask: np.ndarray, rng: np.random.Generator) -> np.ndarray: ...


# --------------------------------------------------------------------------- baselines

class RandomPolicy:
    """Uniform over all HEL actions (the seed's random baseline: illegal actions included, so
    it pays the -Z penalty). With `masked=True`, uniform over the legal actions instead."""

    def __init__(self, masked: bool = False) -> None:
        self.masked = masked
        self.name = "random-masked" if masked else "random"

    def act(self, obs: np.ndarray, mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        b = len(obs)
        if not self.masked:
            return rng.integers(0, N_ACTIONS, size=b)
        m = np.asarray(mask, dtype=bool)
        k = (rng.random(b) * m.sum(1)).astype(np.int64)
        return np.argmax(np.cumsum(m, axis=1) > k[:, None], axis=1)


class RulePolicy:
    """Hand-written HEL (a stand-in for the seed's HBATN baseline), from the belief state only.

    In order: the object in hand is not rejected (O MATCH) -> hand it over; rejected (O
    MISMATCH) -> put it back; the type is missing or rejected (O_T UNKNOWN / MISMATCH) -> ask
    for the object; no location from ELD yet (L UNKNOWN) -> ask for the location; the
    location was rejected (L MISMATCH) -> open the next unexplored one (search); otherwise
    (type and location given) -> take out and show the best candidate (verify_object).
    It never verifies. Every choice is legal in the state it is made in.
    """

    name = "rule"

    def __init__(self, layout: ObservationLayout | None = None) -> None:
        self.codec = ObsCodec(layout or ObservationLayout())

    def decide(self, f: ObsFields) -> np.ndarray:
        """Actions for decoded observations (the rules of the class docstring)."""
        o_t, loc, obj = f.state[:, 0], f.state[:, 1], f.state[:, 2]
        return np.select(
            [obj == Var.MATCH, obj == Var.MISMATCH, o_t != Var.MATCH, loc == Var.UNKNOWN, loc == Var.MISMATCH],
            [A["hand_over"], A["put_back"], A["ask_object"], A["ask_location"], A["search_location"]],
            A["verify_object"])

    def act(self, obs: np.ndarray, mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return self.decide(self.codec.fields(obs))


class ExhaustivePolicy:
    """The exhaustive-search script: search, show, hand over, put back, next, in a fixed order.

    It reads the action mask and HEL's own previous action (`last`, what a robot knows of itself;
    `group_actor` passes the env's info["hel_action"]), never the observation: no belief state,
    no perceived act. In order: an object in hand that was just handed over (refused: the
    dialogue goes on) -> put it back; any other object in hand -> hand it over; verify_object
    legal -> show the next object (the env takes out the best match not yet shown at the
    hypothesised location, opening it first: the search); no type yet (verify_type illegal) ->
    ask for the object; otherwise (no location yet) -> ask where it is (a search without a
    location given leaves L unknown, so nothing could ever be shown there). Every choice is legal.
    It succeeds by trying everything: a listening IM must match it in fewer turns and wrong
    hand-overs. Without `last` (a single call, as `chat` makes) it hands over what it holds.
    """

    name = "exhaustive"
    #: `group_actor` passes HEL's previous action as `last` to a policy with this attribute set
    reads_last_action = True

    def decide(self, mask: np.ndarray, last: np.ndarray | None = None) -> np.ndarray:
        """Actions for action masks [B, 9] and HEL's previous actions [B] (the rules above)."""
        m = np.asarray(mask, dtype=bool)
        prev = np.full(len(m), -1, np.int64) if last is None else np.asarray(last)
        holding = m[:, A["hand_over"]]
        return np.select(
            [holding & (prev == A["hand_over"]), holding, m[:, A["verify_object"]], ~m[:, A["verify_type"]]],
            [A["put_back"], A["hand_over"], A["verify_object"], A["ask_object"]], A["ask_location"])

    def act(self, obs: np.ndarray, mask: np.ndarray, rng: np.random.Generator | None = None,
            last: np.ndarray | None = None) -> np.ndarray:
        return self.decide(mask, last)


# --------------------------------------------------------------------------- corpus expert

class CorpusExpert:
    """HEL's most frequent corpus action for the same (IM state, perceived user act).

    Back-off, tried in order for each observation (`EXPERT_LEVELS`):
      1. full key: state + DA + spoken slots (type / attribute / location) + pointing class
         + H-O action, exactly the observation's content;
      2. (state, DA);
      3. (state);
      4. `RulePolicy`.
    At each level the counts of actions whose preconditions fail in that state are dropped
    (corpus HEL sometimes verifies what the replayed state does not have yet); a level whose
    remaining counts are all zero passes on to the next. Ties go to the lowest action id.
    The decision for every possible observation is tabulated at fit / load time, so `act`
    is one array lookup. The given `mask` is not consulted: the table already obeys the
    preconditions of the state in the observation, which is what the mask encodes.
    """

    name = "expert"

    def __init__(self, layout: ObservationLayout, full: dict[int, np.ndarray], state_da: np.ndarray,
                 state: np.ndarray, n_rows: int) -> None:
        self.codec = ObsCodec(layout)
        self.full_counts = full
        self.state_da_counts = state_da  # [27 * n_da, 9]
        self.state_counts = state  # [27, 9]
        self.n_rows = n_rows
        self.table, self.level_table, self.count_table = self._tabulate()

    # ------------------------------------------------------------------ fitting
    @classmethod
    def fit(cls, replay_df: pd.DataFrame, layout: ObservationLayout | None = None) -> CorpusExpert:
        """Count HEL's actions per key over replay rows (`replay.replay_corpus`); rows without
        a HEL response (hel_action -1) are skipped."""
        layout = layout or ObservationLayout()
        rows = replay_df[replay_df["hel_action"] >= 0]
        if rows.empty:
            raise ValueError("no replayed turn with a HEL action to fit the expert on")
        codec = ObsCodec(layout)
        f = codec.fields(np.stack(rows["obs"].to_numpy()))
        actions = rows["hel_action"].to_numpy(np.int64)
        keys = codec.key(f)
        full: dict[int, np.ndarray] = {}
        for k, a in zip(keys.tolist(), actions.tolist(), strict=True):
            full.setdefault(k, np.zeros(N_ACTIONS, np.int64))[a] += 1
        state_da = np.zeros((27 * codec.n_da, N_ACTIONS), np.int64)
        np.add.at(state_da, (f.state_index * codec.n_da + f.da, actions), 1)
        state = np.zeros((27, N_ACTIONS), np.int64)
        np.add.at(state, (f.state_index, actions), 1)
        return cls(layout, full, state_da, state, len(rows))

    @classmethod
    def from_tables(cls, tables: str | Path, inventory: Inventory, splits: Path | None, sessions: Sequence[str],
                    ) -> CorpusExpert:
        """Fitted on the replay of `tables`/moves.parquet and tasks.parquet, on the sessions whose split
        (`splits`, else the default session split) is one of `sessions`."""
        moves, tasks = read_tables(tables)
        split = load_or_make_split(splits, moves["session_id"].astype(str).unique().tolist(), tables)
        fit = sessions_of(split, *sessions)
        moves = moves[moves["session_id"].astype(str).isin(fit)]
        tasks = tasks[tasks["session_id"].astype(str).isin(fit)]
        replay = replay_corpus(moves, tasks, inventory)
        try:
            return cls.fit(replay, ObservationLayout(inventory))
        except ValueError as exc:
            raise InputError(tables, f"{exc} (sessions of split {'/'.join(sessions)})") from None

    def _tabulate(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Decision, back-off level and the legal action counts of the deciding level for every
        key code (all zero where the rule policy decides)."""
        c = self.codec
        f = c.all_fields()
        st = f.state_index
        legal = LEGAL_BY_STATE[st]
        table = RulePolicy(c.layout).decide(f).astype(np.int64)
        level = np.full(c.size, EXPERT_LEVELS.index("rule"), np.int8)
        full = np.zeros((c.size, N_ACTIONS), np.int64)
        chosen = np.zeros((c.size, N_ACTIONS), np.int64)
        if self.full_counts:
            codes = np.fromiter(self.full_counts, np.int64, len(self.full_counts))
            full[codes] = np.stack(list(self.full_counts.values()))
        # coarsest level first, finer levels overwrite where they have legal counts
        for name, counts in (("state", self.state_counts[st]),
                             ("state_da", self.state_da_counts[st * c.n_da + f.da]), ("full", full)):
            counts = np.where(legal, counts, 0)
            has = counts.sum(1) > 0
            table = np.where(has, counts.argmax(1), table)
            level = np.where(has, EXPERT_LEVELS.index(name), level).astype(np.int8)
            chosen = np.where(has[:, None], counts, chosen)
        return table, level, chosen

    # ------------------------------------------------------------------ acting
    def keys(self, obs: np.ndarray) -> np.ndarray:
        """The full key code of each observation (the row of every table)."""
        return self.codec.key(self.codec.fields(obs))

    def act(self, obs: np.ndarray, mask: np.ndarray | None = None,
            rng: np.random.Generator | None = None) -> np.ndarray:
        return self.table[self.keys(obs)]

    def eligible(self, obs: np.ndarray, min_share: float) -> np.ndarray:
        """[B, 9] bool: the actions the fitted corpus helpers took in the observation's key (belief
        state and perceived act) with at least `min_share` of that key's legal counts, at the level
        the back-off decides on; all False where no level has counts (the `rule` level). Only
        counted actions: the table's own decision is not added."""
        return self.eligible_at(self.keys(obs), min_share)

    def eligible_at(self, keys: np.ndarray, min_share: float) -> np.ndarray:
        """`eligible` of key codes (`keys`), for callers that also need the keys themselves."""
        counts = self.count_table[keys].astype(np.float64)
        total = counts.sum(1, keepdims=True)
        return (counts > 0) & (counts >= min_share * total)

    def evidence_at(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per key code: whether some back-off level has counts (the rule policy does not decide)
        and whether the full key has."""
        level = self.level_table[keys]
        return level != EXPERT_LEVELS.index("rule"), level == EXPERT_LEVELS.index("full")

    def levels(self, obs: np.ndarray) -> list[str]:
        """Which back-off level decided each observation (for inspection and tests)."""
        return [EXPERT_LEVELS[i] for i in self.level_table[self.keys(obs)]]

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict[str, Any]:
        c = self.codec
        inv = c.layout.inventory

        def rec(parts: tuple[int, ...], counts: np.ndarray) -> dict[str, Any]:
            return {**c.describe(*(int(x) for x in parts)), "counts": [int(x) for x in counts]}

        return {
            "format": EXPERT_FORMAT, "n_rows": self.n_rows, "actions": list(ACTION_ID),
            "levels": list(EXPERT_LEVELS), "da_tags": list(inv.da_tags), "ho_actions": list(inv.ho_actions),
            "full": [rec(np.unravel_index(k, c.dims), self.full_counts[k]) for k in sorted(self.full_counts)],
            "state_da": [rec(divmod(i, c.n_da), v) for i, v in enumerate(self.state_da_counts) if v.any()],
            "state": [rec((i,), v) for i, v in enumerate(self.state_counts) if v.any()],
        }

    def save(self, path: str | Path) -> None:
        """Write the counts as readable JSON (atomically); the table is rebuilt on load."""
        atomic_write_text(json.dumps(self.to_dict(), indent=1) + "\n", path)

    @classmethod
    def load(cls, path: str | Path, layout: ObservationLayout | None = None) -> CorpusExpert:
        path = Path(path)
        layout = layout or ObservationLayout()
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:  # ValueError: JSON errors and bytes that are not UTF-8
            raise InputError(path, f"cannot read the expert ({exc.__class__.__name__})") from None
        if not isinstance(data, dict) or data.get("format") != EXPERT_FORMAT:
            raise InputError(path, f"not a corpus expert file (format {EXPERT_FORMAT!r} expected)")
        inv = layout.inventory
        if data.get("da_tags") != list(inv.da_tags) or data.get("ho_actions") != list(inv.ho_actions):
            raise InputError(path, "expert was fitted for another DA / H-O inventory")
        c = ObsCodec(layout)
        blank = {"da": "none", "slots": [], "point": "none", "ho": "none"}

        def counts(rec: dict[str, Any]) -> np.ndarray:
            v = np.asarray(rec.get("counts"), dtype=np.int64)
            if v.shape != (N_ACTIONS,) or (v < 0).any():
                raise InputError(path, f"bad counts in {rec!r}")
            return v

        try:
            full = {int(np.ravel_multi_index(c.parse(r, path), c.dims)): counts(r) for r in data["full"]}
            state_da = np.zeros((27 * c.n_da, N_ACTIONS), np.int64)
            for r in data["state_da"]:
                st, da, *_ = c.parse({**blank, **r}, path)
                state_da[st * c.n_da + da] = counts(r)
            state = np.zeros((27, N_ACTIONS), np.int64)
            for r in data["state"]:
                state[c.parse({**blank, **r}, path)[0]] = counts(r)
            n_rows = int(data["n_rows"])
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(path, f"incomplete expert file ({exc.__class__.__name__}: {exc})") from None
        return cls(layout, full, state_da, state, n_rows)


# --------------------------------------------------------------------------- Q-network

class QPolicy:
    """Greedy HEL from a `QNetwork`: argmax_a q(s, a).

    `masked=False` (the seed's agent, default of the paper presets): the argmax runs over
    every action; the agent has learnt to avoid illegal ones from the -Z penalty. With
    `masked=True` the argmax is restricted to the environment's mask.
    """

    def __init__(self, net: QNetwork, masked: bool = False, name: str = "qnet") -> None:
        self.net = net  # greedy() runs it in eval mode (no dropout) and restores the mode
        self.masked = masked
        self.name = name

    def act(self, obs: np.ndarray, mask: np.ndarray | None = None,
            rng: np.random.Generator | None = None) -> np.ndarray:
        return self.net.greedy(obs, mask if self.masked else None)

    @classmethod
    def load(cls, folder: str | Path, masked: bool | None = None) -> QPolicy:
        """A checkpoint folder (`QNetwork.save`); `masked` None = what the checkpoint recorded
        (config.json "policy": {"masked": ...}), else False."""
        folder = Path(folder)
        net = QNetwork.load(folder)
        if masked is None:
            meta = json.loads((folder / "config.json").read_text(encoding="utf-8"))
            masked = bool((meta.get("policy") or {}).get("masked", False))
        return cls(net, masked=masked, name=f"qnet:{folder.name}")


def load_policy(spec: str, layout: ObservationLayout | None = None) -> Policy:
    """"random", "random-masked", "rule", "exhaustive", "expert:PATH" (expert.json), "qnet:PATH" (a
    checkpoint folder, or a DAgger run folder: its `init_episode` checkpoint, the one DQN starts
    from; "qnet-masked:PATH" forces the masked argmax)."""
    kind, sep, arg = spec.partition(":")
    if kind == "random" and not sep:
        return RandomPolicy()
    if kind == "random-masked" and not sep:
        return RandomPolicy(masked=True)
    if kind == "rule" and not sep:
        return RulePolicy(layout)
    if kind == "exhaustive" and not sep:
        return ExhaustivePolicy()
    if kind == "expert" and arg:
        return CorpusExpert.load(arg, layout)
    if kind in ("qnet", "qnet-masked") and arg:
        return QPolicy.load(resolve_init(Path(arg)), masked=True if kind == "qnet-masked" else None)
    raise InputError(spec, "unknown policy spec (random | random-masked | rule | exhaustive | expert:PATH | "
                           "qnet:PATH | qnet-masked:PATH)")


# --------------------------------------------------------------------------- quick evaluation

@dataclass(frozen=True)
class RolloutStats:
    """Means over finished dialogues: success rate, turns, return, share of illegal actions."""

    episodes: int
    success: float
    turns: float
    reward: float
    illegal: float

    def as_dict(self, prefix: str = "") -> dict[str, float]:
        return {f"{prefix}{k}": float(v) for k, v in vars(self).items() if k != "episodes"}


def evaluate_policy(policy: Policy, env: BatchedFindTaskEnv, seed: int,
                    rng: np.random.Generator | None = None) -> RolloutStats:
    """Run one dialogue per slot of `env` (built with autoreset=False), slot i seeded with
    seed + i, until all have ended; the training curves' greedy evaluation."""
    return evaluate_together([policy], env, seed, None if rng is None else [rng])[0]


def group_actor(policies: Sequence[Policy], rngs: Sequence[np.random.Generator], bounds: Sequence[int],
                whole_groups: bool = False) -> Actor:
    """A `rollout` actor for consecutive slot groups: policy g acts with its generator rngs[g] for
    the slots bounds[g] .. bounds[g + 1] - 1, on its running slots only, or with `whole_groups` on
    all of its group's slots (finished ones included) while any of them runs; not at all once its
    group has ended. Which rows a policy sees decides what its generator draws, so each caller
    keeps the choice it was written with. A policy with `reads_last_action` also gets HEL's
    previous action of those rows (info["hel_action"]) as `last`."""
    edges = np.asarray(bounds, np.int64)

    def act(obs: np.ndarray, info: dict[str, Any], rows: np.ndarray) -> np.ndarray:
        actions = np.zeros(len(obs), np.int64)
        cut = np.searchsorted(rows, edges).tolist()  # group g's running rows: rows[cut[g]:cut[g + 1]]
        for g, (policy, rng) in enumerate(zip(policies, rngs, strict=True)):
            if cut[g + 1] > cut[g]:
                sel = slice(int(edges[g]), int(edges[g + 1])) if whole_groups else rows[cut[g]:cut[g + 1]]
                own = {"last": info["hel_action"][sel]} if getattr(policy, "reads_last_action", False) else {}
                actions[sel] = policy.act(obs[sel], info["action_mask"][sel], rng, **own)
        return actions

    return act


def evaluate_together(policies: Sequence[Policy], env: BatchedFindTaskEnv, seed: int,
                      rngs: Sequence[np.random.Generator] | None = None) -> list[RolloutStats]:
    """`evaluate_policy` of each policy on k = env.n / len(policies) dialogues, all in one env:
    policy j plays the slots j·k .. j·k + k - 1, slot j·k + i seeded with seed + i, so every policy
    meets the dialogues that `evaluate_policy(policy, env of k slots, seed)` gives it, with the
    same statistics: a slot's dialogue depends on its seed and its actions only. Each policy acts
    on its own block of k rows, with its own generator (`rngs`, one per policy; default
    default_rng(seed) each), while that block has a dialogue running. One env step for all policies
    instead of one per policy: how the training loops evaluate their checkpoints at the end."""
    if env.autoreset:
        raise ValueError("evaluate_together needs an environment built with autoreset=False")
    m = len(policies)
    if not m:
        raise ValueError("evaluate_together needs at least one policy")
    k, rest = divmod(env.n, m)
    if rest or not k:
        raise ValueError(f"{env.n} environment slots do not split into {m} equal blocks")
    rngs = list(rngs) if rngs is not None else [np.random.default_rng(seed) for _ in range(m)]
    if len(rngs) != m:
        raise ValueError(f"{len(rngs)} generators for {m} policies")
    tally = EpisodeTally(env.n)
    rollout(env, group_actor(policies, rngs, range(0, env.n + 1, k), whole_groups=True), [tally],
            seed=[seed + i for i in range(k)] * m)
    illegal, steps = tally.illegal.reshape(m, k).sum(axis=1), tally.turns.reshape(m, k).sum(axis=1)
    blocks = [slice(j * k, (j + 1) * k) for j in range(m)]
    return [RolloutStats(k, float(tally.success[b].mean()), float(tally.turns[b].mean()),
                         float(tally.reward[b].mean()), int(illegal[j]) / max(int(steps[j]), 1))
            for j, b in enumerate(blocks)]


#: the most slots one env of `evaluate_in_groups` holds (about 2.5 KB of env state each)
MAX_EVAL_SLOTS = 16_384


def evaluate_in_groups(policies: Sequence[Policy], episodes: int, config: EnvConfig, inventory: Inventory | None,
                       user: UserPolicy | None, seed: int) -> list[RolloutStats]:
    """`evaluate_together` of `policies` on `episodes` dialogues each (seeds seed .. seed +
    episodes - 1), as many policies to an env as MAX_EVAL_SLOTS allows (at least one): the same
    statistics however they are grouped, with memory bounded for long runs."""
    per_env = max(1, MAX_EVAL_SLOTS // episodes)
    stats: list[RolloutStats] = []
    for start in range(0, len(policies), per_env):
        group = policies[start:start + per_env]
        env = BatchedFindTaskEnv(episodes * len(group), config, inventory, user, autoreset=False)
        stats += evaluate_together(group, env, seed)
    return stats
