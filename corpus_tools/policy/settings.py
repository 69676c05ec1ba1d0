"""Settings of train-policy: the `dagger:` and `dqn:` config sections and the stage's inputs.

Light (no torch), so `corpus-tools train-policy --help` and the workflow's config check import it
fast; `dagger` and `dqn` import their config from here.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, get_args

import numpy as np

from corpus_tools.core.spec import RewardConfig
from corpus_tools.core.trainer import TrainerSettings
from corpus_tools.env.config import EnvConfig

Preset = Literal["paper", "alternative", "cold"]
PRESETS: tuple[str, ...] = get_args(Preset)


@dataclass(frozen=True)
class NetworkSettings(TrainerSettings):
    """The HEL Q-network both trainers build (the seed's: two fully connected layers, dropout)."""

    #: width of the first hidden layer
    hidden1: int = 128
    #: width of the second hidden layer
    hidden2: int = 64


@dataclass(frozen=True)
class DAggerConfig(NetworkSettings):
    """DAgger hyperparameters (the seed's warm-up where it says, ours elsewhere).

    The expert's action is executed with probability beta_i = beta0 * beta_decay ** (i - 1) in
    episode i; beta0 = 0 is the paper's wording (expert actions recorded, not executed, from the
    first episode on), beta0 = 1 the classic DAgger start.
    """

    #: DAgger episodes (the seed's: 25)
    episodes: int = 25
    #: dialogues collected per episode
    rollouts: int = 64
    #: the rollout environment (the seed's: error module at 25 %, at most 25 turns; the paper's reward,
    #: the reached-M penalty at the turn limit)
    env: EnvConfig = field(default_factory=lambda: EnvConfig(error_rate=0.25, max_turns=25,
                                                             reward=RewardConfig()))
    #: probability that the expert's action is executed in episode 1
    beta0: float = 0.0
    #: factor of that probability from one episode to the next
    beta_decay: float = 0.0
    #: cross-entropy training epochs per episode (Adam), on everything aggregated so far
    epochs: int = 4
    #: greedy evaluation dialogues per checkpoint (fixed seeds)
    eval_rollouts: int = 200
    #: the checkpoint DQN starts from (the seed's: 10)
    init_episode: int = 10

    def __post_init__(self) -> None:
        self.check(("episodes", "rollouts", "epochs", "hidden1", "hidden2", "eval_rollouts"),
                   beta0=0 <= self.beta0 <= 1, beta_decay=0 <= self.beta_decay <= 1,
                   init_episode=1 <= self.init_episode)

    def beta(self, episode: int) -> float:
        """Probability that the expert's action is executed in `episode` (1-based)."""
        return self.beta0 * self.beta_decay ** (episode - 1)


#: DQN's schedule counters that may be 0 (0 switches a schedule off)
_SCHEDULES = ("learning_starts", "train_every_episodes", "gradient_steps", "target_sync_episodes",
              "train_every_steps", "target_sync_steps", "eps_decay_episodes", "eval_every", "checkpoint_every")


@dataclass(frozen=True)
class DQNConfig(NetworkSettings):
    """DQN hyperparameters; `paper()`, `alternative()` and `cold()` are the presets.

    The update schedule is either per episodes (train_every_episodes = C, gradient_steps = K per
    optimisation, target_sync_episodes = mC) or per transitions (train_every_steps,
    target_sync_steps); 0 switches a schedule off. The network fields apply to a random init
    (a checkpoint brings its own). The windows' networks are kept and evaluated together after the
    last episode (`evaluate_in_groups`).
    """

    #: dialogues to train on
    episodes: int = 6000
    #: dialogues stepped together by the per-step schedule (the per-episode schedules play each phase's
    #: C dialogues together)
    n_envs: int = 100
    #: the training environment (the paper's reward with M = 20, the error module at 25 % as in the warm-up)
    env: EnvConfig = field(default_factory=lambda: EnvConfig(error_rate=0.25))
    #: "checkpoint" (policy and target from --init) or "random"
    init: Literal["checkpoint", "random"] = "checkpoint"
    #: discount factor
    gamma: float = 0.9
    #: TD loss: squared error or Huber
    loss: Literal["mse", "huber"] = "mse"
    #: gradient-norm clipping (0: none)
    max_grad_norm: float = 0.0
    #: replay capacity in transitions
    buffer_size: int = 50_000
    #: transitions in replay before the first update
    learning_starts: int = 1000
    #: per-episode schedule: optimise every this many episodes (C)
    train_every_episodes: int = 500
    #: per-episode schedule: gradient steps per optimisation (K)
    gradient_steps: int = 500
    #: per-episode schedule: copy the target network every this many episodes (mC)
    target_sync_episodes: int = 2000
    #: per-step schedule: one update per this many transitions
    train_every_steps: int = 0
    #: per-step schedule: copy the target network every this many transitions
    target_sync_steps: int = 0
    #: epsilon-greedy exploration rate at the start
    eps_start: float = 0.3
    #: exploration rate after the decay
    eps_end: float = 0.02
    #: episodes of the linear decay from eps_start to eps_end
    eps_decay_episodes: int = 3000
    #: restrict argmax (acting and target) and random exploration to legal actions
    masked: bool = False
    #: output rescaling of a checkpoint init (docs/ARCHITECTURE.md, "DQN")
    logit_scale: float = 0.1
    #: value offset of a checkpoint init (none: the initial evaluation's mean return)
    value_offset: float | None = None
    #: margin of the DQfD large-margin term towards the corpus expert's action
    margin: float = 0.8
    #: weight of the large-margin term (0: off)
    margin_weight: float = 0.0
    #: episodes per metrics window
    log_every: int = 100
    #: greedy evaluation every this many episodes (a multiple of log_every; the last window always is)
    eval_every: int = 500
    #: fixed dialogues of each greedy evaluation
    eval_episodes: int = 200
    #: episodes between checkpoints (0: the final one only)
    checkpoint_every: int = 500
    #: the network the run outputs ("final"): the last one, or the evaluated one with the best greedy
    #: evaluation return (the trainer's own fixed dialogues; the later one on a tie)
    keep: Literal["last", "best"] = "last"

    def __post_init__(self) -> None:
        self.check(("episodes", "n_envs", "buffer_size", "hidden1", "hidden2", "log_every", "eval_episodes"),
                   **{n: isinstance(getattr(self, n), int) and getattr(self, n) >= 0 for n in _SCHEDULES},
                   init=self.init in ("checkpoint", "random"), loss=self.loss in ("mse", "huber"),
                   keep=self.keep in ("last", "best"),
                   eps_start=0 <= self.eps_end <= self.eps_start <= 1, gamma=0 <= self.gamma <= 1,
                   max_grad_norm=self.max_grad_norm >= 0, logit_scale=self.logit_scale > 0,
                   margin=self.margin >= 0, margin_weight=self.margin_weight >= 0)
        if bool(self.train_every_episodes) == bool(self.train_every_steps):
            raise ValueError("set exactly one of train_every_episodes (paper) and train_every_steps")
        if self.train_every_episodes and not (self.gradient_steps and self.target_sync_episodes):
            raise ValueError("the per-episode schedule needs gradient_steps and target_sync_episodes")
        if self.train_every_steps and not self.target_sync_steps:
            raise ValueError("the per-step schedule needs target_sync_steps")
        if self.eval_every and self.eval_every % self.log_every:
            raise ValueError("eval_every must be a multiple of log_every")

    def epsilon(self, finished: int | np.ndarray) -> float | np.ndarray:
        """Exploration rate of an episode that starts after `finished` dialogues (linear decay, then
        constant); elementwise for an array."""
        finished = np.asarray(finished, np.float64)
        frac = np.minimum(finished / self.eps_decay_episodes, 1.0) if self.eps_decay_episodes else np.ones_like(finished)
        return (1.0 - frac) * self.eps_start + frac * self.eps_end

    # ------------------------------------------------------------------ presets
    @classmethod
    def paper(cls) -> DQNConfig:
        """The seed's schedule: optimise every C = 500 episodes, target every mC = 2000, 6,000 episodes,
        from the DAgger warm start, with the large-margin term towards the corpus expert (weight 1;
        without it the warm start collapses in the first phase: docs/ARCHITECTURE.md, "DQN")."""
        return cls(margin_weight=1.0)

    @classmethod
    def alternative(cls) -> DQNConfig:
        """Per-step DQN (our choice): an update every 4 transitions, Huber loss, target copy every
        1,000 transitions, masked argmax, 15,000 episodes from the same warm start with epsilon decaying
        over the first 8,000, keeping the evaluated network with the best greedy return (all chosen on
        the trainer's own greedy evaluation: docs/ARCHITECTURE.md, "DQN")."""
        return cls(loss="huber", train_every_episodes=0, gradient_steps=0, target_sync_episodes=0,
                   train_every_steps=4, target_sync_steps=1000, lr=5e-4, masked=True, max_grad_norm=10.0,
                   episodes=15_000, eps_decay_episodes=8_000, keep="best")

    @classmethod
    def cold(cls) -> DQNConfig:
        """The ablation: the paper's schedule from random weights, 10,000 episodes, no expert in
        any form (no margin term)."""
        return cls(init="random", episodes=10_000)

    @classmethod
    def preset(cls, name: str) -> DQNConfig:
        if name not in PRESETS:
            raise ValueError(f"unknown DQN preset {name!r} (one of {PRESETS})")
        return getattr(cls, name)()

    @classmethod
    def presets(cls) -> dict[str, DQNConfig]:
        """Every preset by name (train-policy --preset; the first is the default)."""
        return {name: cls.preset(name) for name in PRESETS}


def train_policy_inputs(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--algo", required=True, choices=("dagger", "dqn"),
                        help="DAgger warm-up from the corpus expert, or DQN")
    parser.add_argument("--init", type=Path, help="dqn: checkpoint, or DAgger output folder (its checkpoint of "
                                                  "the init_episode it was trained with)")
    parser.add_argument("--preset", choices=PRESETS, help=f"dqn: the settings the dqn section changes "
                                                          f"(default: {PRESETS[0]})")
