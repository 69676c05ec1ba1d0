"""The one rollout engine: batched dialogues on a `BatchedFindTaskEnv`, an actor and observers.

Every loop that plays dialogues is a call of `rollout` (as Stable-Baselines3 keeps one rollout
collection and one evaluation loop and hands their steps to callbacks): the evaluation's runs,
the training curves' greedy evaluations, fidelity's simulated dialogues, MCAP recording,
DAgger's collection and both DQN schedules. What differs between them is only

- the actor, `actor(obs, info, rows) -> actions [n]`: the observations and info of all n slots
  and the slots still running (`rows`, ascending); the env ignores a finished slot's action, so
  an actor decides itself which rows it evaluates (a policy's generator is consumed by the rows
  it acts on, which each caller keeps as it was), and
- the observers: `Observer.on_reset` gets the reset's (obs, info), `Observer.on_step` every
  `Step` (rows, actions, obs / info before and after, reward, terminated, truncated), in the
  order the observers were given.

Without autoreset the slots play to their ends; with autoreset (finished slots restart in the
same step) `until` says when to stop. `until` is asked before each step.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np

from corpus_tools.env.find_task import BatchedFindTaskEnv

#: (obs [n, d], info, running rows) -> actions [n]
Actor = Callable[[np.ndarray, dict[str, Any], np.ndarray], np.ndarray]


class Step(NamedTuple):
    """One env step as observers see it. `rows`: the slots that were running and acted (ascending);
    `actions` [n]: what the env got; `obs` / `info`: before the step; `next_obs` / `next_info`:
    what the step returned (with autoreset a finished slot's new episode: its last observation is
    next_info["final_obs"]); reward, terminated, truncated [n] (zero / False for finished slots)."""

    rows: np.ndarray
    actions: np.ndarray
    obs: np.ndarray
    info: dict[str, Any]
    next_obs: np.ndarray
    next_info: dict[str, Any]
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray


class Observer:
    """What `rollout` hands the reset and every step to; both methods do nothing unless overridden."""

    def on_reset(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        """The reset's observations and info (before the first step)."""

    def on_step(self, step: Step) -> None:
        """One step (`Step`)."""


def rollout(env: BatchedFindTaskEnv, actor: Actor, observers: Sequence[Observer] = (), *,
            seed: int | Sequence[int | None], until: Callable[[], bool] | None = None
            ) -> tuple[np.ndarray, dict[str, Any]]:
    """Reset `env` with `seed` and step it with `actor`'s actions, handing the reset and every step
    to `observers`, until no slot runs (without autoreset) or `until()` is True (asked before each
    step; required with autoreset). Returns the last (obs, info)."""
    if env.autoreset and until is None:
        raise ValueError("an autoreset environment never runs out of episodes: give `until`")
    obs, info = env.reset(seed=seed)
    for observer in observers:
        observer.on_reset(obs, info)
    while True:
        rows = np.flatnonzero(info["active"])
        if not len(rows) or (until is not None and until()):
            return obs, info
        actions = actor(obs, info, rows)
        next_obs, reward, terminated, truncated, next_info = env.step(actions)
        step = Step(rows, actions, obs, info, next_obs, next_info, reward, terminated, truncated)
        for observer in observers:
            observer.on_step(step)
        obs, info = next_obs, next_info


class EpisodeTally(Observer):
    """Per slot since the reset (an env without autoreset): return, turns played, success and
    illegal actions."""

    def __init__(self, n: int) -> None:
        self.reward = np.zeros(n)
        self.turns = np.zeros(n, np.int64)
        self.success = np.zeros(n, bool)
        self.illegal = np.zeros(n, np.int64)

    def on_step(self, step: Step) -> None:
        self.reward += step.reward
        self.turns += step.info["active"]
        self.success |= step.terminated
        self.illegal += step.next_info["illegal"]  # False for the slots that did not act
