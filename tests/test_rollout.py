"""The rollout engine (`env.rollout`): what it hands the actor and the observers, and when it stops."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from corpus_tools.core.spec import N_ACTIONS
from corpus_tools.env.find_task import BatchedFindTaskEnv, EnvConfig
from corpus_tools.env.rollout import EpisodeTally, Observer, Step, rollout
from corpus_tools.policy.policies import group_actor

CONFIG = EnvConfig(max_turns=6, ssre=0.1, wrong_da=0.1, wrong_point=0.1)


def random_actor(seed: int):
    """An actor of uniform actions for every slot, remembering what it was given."""
    rng = np.random.default_rng(seed)
    calls: list[tuple[np.ndarray, np.ndarray]] = []

    def act(obs: np.ndarray, info: dict[str, Any], rows: np.ndarray) -> np.ndarray:
        calls.append((obs.copy(), rows.copy()))
        return rng.integers(0, N_ACTIONS, len(obs))

    return act, calls


class Recorder(Observer):
    """Writes every call into a shared event list, under its own name."""

    def __init__(self, name: str, events: list[tuple[str, str]]) -> None:
        self.name, self.events = name, events
        self.steps: list[Step] = []

    def on_reset(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        self.events.append((self.name, "reset"))
        self.reset_obs = obs

    def on_step(self, step: Step) -> None:
        self.events.append((self.name, "step"))
        self.steps.append(step)


def test_observers_get_the_reset_then_every_step_in_the_order_given():
    events: list[tuple[str, str]] = []
    first, second = Recorder("first", events), Recorder("second", events)
    actor, calls = random_actor(0)
    env = BatchedFindTaskEnv(5, CONFIG, autoreset=False)
    rollout(env, actor, [first, second], seed=11)
    n_steps = len(calls)
    assert 1 <= n_steps <= CONFIG.turn_limit
    assert events == [("first", "reset"), ("second", "reset")] + [("first", "step"), ("second", "step")] * n_steps
    assert all(a is b for a, b in zip(first.steps, second.steps, strict=True))  # the same Step object for both
    assert not env.active.any()


def test_steps_hand_over_the_running_rows_and_the_observations_before_and_after():
    recorder = Recorder("r", [])
    actor, calls = random_actor(1)
    env = BatchedFindTaskEnv(7, CONFIG, autoreset=False)
    last_obs, last_info = rollout(env, actor, [recorder], seed=3)
    steps = recorder.steps
    np.testing.assert_array_equal(steps[0].obs, recorder.reset_obs)
    np.testing.assert_array_equal(steps[0].rows, np.arange(7))
    for k, step in enumerate(steps):
        seen_obs, seen_rows = calls[k]
        np.testing.assert_array_equal(step.obs, seen_obs)  # what the actor acted on
        np.testing.assert_array_equal(step.rows, seen_rows)
        np.testing.assert_array_equal(step.rows, np.flatnonzero(step.info["active"]))
        finished = np.setdiff1d(np.arange(7), step.rows)
        assert not step.reward[finished].any() and not step.terminated[finished].any()
        if k + 1 < len(steps):
            np.testing.assert_array_equal(steps[k + 1].obs, step.next_obs)
            np.testing.assert_array_equal(steps[k + 1].rows, np.flatnonzero(step.next_info["active"]))
            assert set(steps[k + 1].rows) <= set(step.rows)
    assert (steps[-1].terminated | steps[-1].truncated)[steps[-1].rows].all()  # the last step ends the rest
    np.testing.assert_array_equal(last_obs, steps[-1].next_obs)
    assert last_info is steps[-1].next_info and not last_info["active"].any()


def test_rollout_plays_what_the_hand_written_loop_plays():
    """The same env, seeds and actions as the loop every caller used to write: identical rewards and
    flags per step, and EpisodeTally sums them per slot."""
    n, seed = 9, 5
    tally = EpisodeTally(n)
    recorder = Recorder("r", [])
    rollout(BatchedFindTaskEnv(n, CONFIG, autoreset=False), random_actor(2)[0], [recorder, tally], seed=seed)

    env = BatchedFindTaskEnv(n, CONFIG, autoreset=False)
    rng = np.random.default_rng(2)
    obs, info = env.reset(seed=seed)
    ret, turns, success, illegal = np.zeros(n), np.zeros(n, np.int64), np.zeros(n, bool), np.zeros(n, np.int64)
    k = 0
    while env.active.any():
        active = env.active.copy()
        obs, r, term, trunc, info = env.step(rng.integers(0, N_ACTIONS, n))
        np.testing.assert_array_equal(recorder.steps[k].reward, r)
        np.testing.assert_array_equal(recorder.steps[k].terminated, term)
        np.testing.assert_array_equal(recorder.steps[k].truncated, trunc)
        ret += r
        turns += active
        success |= term
        illegal += info["illegal"]
        k += 1
    assert k == len(recorder.steps)
    np.testing.assert_array_equal(tally.reward, ret)
    np.testing.assert_array_equal(tally.turns, turns)
    np.testing.assert_array_equal(tally.success, success)
    np.testing.assert_array_equal(tally.illegal, illegal)
    assert tally.turns.max() <= CONFIG.turn_limit and illegal.sum() > 0


def test_autoreset_runs_until_the_stop_condition_asked_before_each_step():
    env = BatchedFindTaskEnv(4, CONFIG, autoreset=True)
    recorder = Recorder("r", [])
    asked: list[int] = []

    def until() -> bool:
        asked.append(len(recorder.steps))
        return len(recorder.steps) == 15

    rollout(env, random_actor(3)[0], [recorder], seed=0, until=until)
    assert len(recorder.steps) == 15  # more steps than one episode lasts: slots restarted and went on
    assert asked == list(range(16))  # before every step, and once more to stop
    ended = sum(int((s.terminated | s.truncated).sum()) for s in recorder.steps)
    assert ended >= 4 and all(len(s.rows) == 4 for s in recorder.steps)
    last = recorder.steps[-1]
    assert "final_obs" in last.next_info
    with pytest.raises(ValueError, match="until"):
        rollout(env, random_actor(3)[0], seed=0)


def test_until_stops_an_env_without_autoreset_early():
    recorder = Recorder("r", [])
    rollout(BatchedFindTaskEnv(3, CONFIG, autoreset=False), random_actor(4)[0], [recorder], seed=1,
            until=lambda: len(recorder.steps) == 2)
    assert len(recorder.steps) == 2


class CountingPolicy:
    """A policy that remembers how many rows it was asked about each call."""

    name = "counting"

    def __init__(self) -> None:
        self.sizes: list[int] = []

    def act(self, obs: np.ndarray, mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        self.sizes.append(len(obs))
        return rng.integers(0, N_ACTIONS, len(obs))


@pytest.mark.parametrize("whole_groups", [False, True])
def test_group_actor_asks_each_policy_for_its_own_rows(whole_groups):
    """Group g's policy sees its running rows only (or its whole group while any of it runs) and is
    not asked once its group has ended."""
    sizes = (3, 5)
    bounds = [0, 3, 8]
    policies = [CountingPolicy(), CountingPolicy()]
    recorder = Recorder("r", [])
    actor = group_actor(policies, [np.random.default_rng(0), np.random.default_rng(1)], bounds, whole_groups)
    rollout(BatchedFindTaskEnv(8, CONFIG, autoreset=False), actor, [recorder], seed=2)
    for g, (policy, size) in enumerate(zip(policies, sizes, strict=True)):
        running = [int(((s.rows >= bounds[g]) & (s.rows < bounds[g + 1])).sum()) for s in recorder.steps]
        expected = [size if whole_groups else r for r in running if r]
        assert policy.sizes == expected and expected
