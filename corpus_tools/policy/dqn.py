"""DQN for the HEL interaction manager (Mnih et al. 2013), one readable file in CleanRL's manner.

    y      = r + gamma * (1 - done) * max_a' q_target(s', a')      (a' over legal actions if `masked`)
    loss   = mean( L(q(s, a) - y) )      L = squared error (paper preset) or Huber (alternative)
           + margin_weight * mean( max_a [q(s, a) + margin * (a != a_E)] - q(s, a_E) )
             (optional: the large-margin term of DQfD, Hester et al. 2018, with a_E the corpus
              expert's action on the replayed state s; 0 in the paper's wording)
    acting = epsilon-greedy on q(s, .); epsilon falls linearly from eps_start to eps_end over
             the first eps_decay_episodes finished dialogues, then stays at eps_end

The policy and target networks start from a checkpoint (the DAgger policy after episode
10, `dagger.py`) or from random weights (the cold-start ablation). A DAgger network's
outputs are cross-entropy logits (about +10 for the expert's action, -10 for others), not
returns (about -4 here): bootstrapping from them makes every non-terminal action look
better than succeeding (-1 + 0.9 * 10 > +2). So a checkpoint's output layer is first
rescaled, q0 = logit_scale * logits + value_offset, which keeps its greedy policy
(logit_scale > 0) and puts its outputs on the scale of returns (value_offset default: the
warm-start policy's mean return on the initial evaluation); logit_scale = 1 and
value_offset = 0 give the raw initialisation.

Transitions (s, a, r, s', done) go to a numpy ring-buffer replay memory. `done` is True
only on success (termination); a dialogue cut at M turns is a time limit, so its last
transition bootstraps from s' (its reward already holds the -2r penalty).

The environment is `BatchedFindTaskEnv` with `n_envs` dialogues stepped together (autoreset);
an *episode* is still one finished dialogue, counted in the order they end. The reward and
preconditions are the environment's (the paper's: -r per turn, +2r success, -2r at M turns,
-Z for an illegal action).

Schedules (`DQNConfig`):
- paper: every C = 500 finished episodes run K = 500 minibatch updates (batch 128, Adam
  1e-3, squared TD error plus the margin term with weight 1, gamma 0.9, no clipping); copy the policy network into the target
  network every mC = 2000 episodes; 6,000 episodes; epsilon 0.3 -> 0.02 over the first
  3,000; unmasked argmax. Replay capacity 50,000 transitions: at 8 to 12 turns per training
  dialogue it fills between episodes 4,000 and 6,000 and then replaces the oldest
  transitions, about where the seed saw the degradation. With a target frozen for mC
  episodes, each block of 2,000 episodes is one Bellman backup: three in 6,000 episodes.
- alternative (ours): one update every 4 transitions, Huber loss, target copy every 1,000
  transitions, masked argmax (acting and target), Adam 5e-4 with gradient clipping at 10.
- cold: the paper preset from random weights, 10,000 episodes.

Why a margin (`margin_weight`, `margin`): a warm start knows the value of the expert's action
only. The first optimisation phase pulls the visited (s, a_E) values down to the real returns
while the values of actions the expert never takes stay where the rescaling put them, so the
argmax flips to untried actions and the warm start is lost (measured: greedy success 0.0-0.07
after the first phase on the paper corpus, all seeds). DQfD's large-margin term keeps q(s, a_E)
at least `margin` above the other actions unless the TD error argues otherwise. It needs the
expert (`train_dqn(expert=...)`), which DAgger queried on the same states.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from corpus_tools.core.config import Inventory, section_from_dict
from corpus_tools.core.spec import N_ACTIONS
from corpus_tools.core.tables import write_csv
from corpus_tools.dialogue.features import ObservationLayout
from corpus_tools.env.find_task import BatchedFindTaskEnv, EnvConfig
from corpus_tools.policy.history import EVAL_SEED_OFFSET, write_history
from corpus_tools.policy.policies import (
    LEGAL_BY_STATE,
    CorpusExpert,
    ObsCodec,
    QPolicy,
    evaluate_policy,
)
from corpus_tools.policy.qnet import QNetConfig, QNetwork
from corpus_tools.simulator.usermodel import UserPolicy

PRESETS = ("paper", "alternative", "cold")
WINDOW_COLUMNS = ("episode", "transitions", "updates", "epsilon", "loss", "reward", "success", "turns",
                  "illegal", "expert_agreement", "buffer", "eval_success", "eval_turns", "eval_reward",
                  "eval_illegal")


@dataclass(frozen=True)
class DQNConfig:
    """DQN hyperparameters; `paper()`, `alternative()` and `cold()` are the presets.

    episodes: finished dialogues to train on. n_envs: dialogues stepped together. env: the
    training environment (default: the paper's reward with M = 20 and the error module at
    25 %, as in the warm-up). init: "checkpoint" (policy and target from --init) or "random".
    gamma, lr, batch_size, loss ("mse" | "huber"), max_grad_norm (0 = no clipping): the
    update. buffer_size: replay capacity in transitions. learning_starts: transitions in
    replay before the first update. Update schedule, either per episodes (train_every_episodes
    = C, gradient_steps = K per optimisation, target_sync_episodes = mC) or per transitions
    (train_every_steps: one update per that many transitions, target_sync_steps); 0 switches a
    schedule off. eps_start, eps_end, eps_decay_episodes: the epsilon-greedy schedule. masked:
    restrict argmax (acting and target) and random exploration to legal actions. logit_scale,
    value_offset: the output rescaling of a checkpoint init (module docstring; value_offset
    None = the initial evaluation's mean return). margin, margin_weight: the DQfD large-margin
    term towards the corpus expert's action (0 weight = off). hidden1, hidden2, dropout: the network for a
    random init (a checkpoint brings its own). log_every: episodes per metrics window;
    eval_every: greedy evaluation on eval_episodes fixed dialogues (a multiple of log_every;
    the last window is always evaluated); checkpoint_every: episodes between checkpoints
    (0 = the final one only).
    """

    episodes: int = 6000
    n_envs: int = 100
    env: EnvConfig = field(default_factory=lambda: EnvConfig(error_rate=0.25))
    init: str = "checkpoint"
    gamma: float = 0.9
    lr: float = 1e-3
    batch_size: int = 128
    loss: str = "mse"
    max_grad_norm: float = 0.0
    buffer_size: int = 50_000
    learning_starts: int = 1000
    train_every_episodes: int = 500
    gradient_steps: int = 500
    target_sync_episodes: int = 2000
    train_every_steps: int = 0
    target_sync_steps: int = 0
    eps_start: float = 0.3
    eps_end: float = 0.02
    eps_decay_episodes: int = 3000
    masked: bool = False
    logit_scale: float = 0.1
    value_offset: float | None = None
    margin: float = 0.8
    margin_weight: float = 0.0
    hidden1: int = 128
    hidden2: int = 64
    dropout: float = 0.1
    log_every: int = 100
    eval_every: int = 500
    eval_episodes: int = 200
    checkpoint_every: int = 500
    seed: int = 0

    def __post_init__(self) -> None:
        ints = ("episodes", "n_envs", "batch_size", "buffer_size", "hidden1", "hidden2", "log_every",
                "eval_episodes")
        bad = [n for n in ints if not (isinstance(getattr(self, n), int) and getattr(self, n) > 0)]
        bad += [n for n in ("learning_starts", "train_every_episodes", "gradient_steps", "target_sync_episodes",
                            "train_every_steps", "target_sync_steps", "eps_decay_episodes", "eval_every",
                            "checkpoint_every") if not (isinstance(getattr(self, n), int) and getattr(self, n) >= 0)]
        if bad:
            raise ValueError(f"{bad} must be integers (sizes positive, schedules >= 0)")
        if self.init not in ("checkpoint", "random") or self.loss not in ("mse", "huber"):
            raise ValueError("init must be checkpoint|random and loss mse|huber")
        if not (0 <= self.eps_end <= self.eps_start <= 1 and 0 <= self.gamma <= 1 and self.lr > 0
                and 0 <= self.dropout < 1 and self.max_grad_norm >= 0 and self.logit_scale > 0
                and self.margin >= 0 and self.margin_weight >= 0):
            raise ValueError("need 0 <= eps_end <= eps_start <= 1, gamma in [0, 1], lr > 0, dropout in [0, 1), "
                             "max_grad_norm >= 0, logit_scale > 0")
        if bool(self.train_every_episodes) == bool(self.train_every_steps):
            raise ValueError("set exactly one of train_every_episodes (paper) and train_every_steps")
        if self.train_every_episodes and not (self.gradient_steps and self.target_sync_episodes):
            raise ValueError("the per-episode schedule needs gradient_steps and target_sync_episodes")
        if self.train_every_steps and not self.target_sync_steps:
            raise ValueError("the per-step schedule needs target_sync_steps")
        if self.eval_every and self.eval_every % self.log_every:
            raise ValueError("eval_every must be a multiple of log_every")

    def epsilon(self, finished: int) -> float:
        """Exploration rate after `finished` dialogues (linear decay, then constant)."""
        if self.eps_decay_episodes == 0:
            return self.eps_end
        frac = min(finished / self.eps_decay_episodes, 1.0)
        return (1.0 - frac) * self.eps_start + frac * self.eps_end

    # ------------------------------------------------------------------ presets
    @classmethod
    def paper(cls) -> DQNConfig:
        """The seed's schedule: optimise every C = 500 episodes, target every mC = 2000, 6,000 episodes,
        from the DAgger warm start, with the large-margin term towards the corpus expert (weight 1;
        without it the warm start collapses in the first phase: module docstring)."""
        return cls(margin_weight=1.0)

    @classmethod
    def alternative(cls) -> DQNConfig:
        """Per-step DQN (our choice): an update every 4 transitions, Huber loss, target copy every
        1,000 transitions, masked argmax, 6,000 episodes from the same warm start."""
        return cls(loss="huber", train_every_episodes=0, gradient_steps=0, target_sync_episodes=0,
                   train_every_steps=4, target_sync_steps=1000, lr=5e-4, masked=True, max_grad_norm=10.0)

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
    def from_dict(cls, data: dict[str, Any] | None, base: DQNConfig | None = None,
                  source: object = "<config>") -> DQNConfig:
        return section_from_dict(cls, data, source, base=base or cls(), section="dqn")


# --------------------------------------------------------------------------- replay memory

class ReplayBuffer:
    """Ring buffers of (s, a, r, s', done, legal(s')); the oldest transitions are replaced first."""

    def __init__(self, capacity: int, obs_dim: int, n_actions: int = N_ACTIONS) -> None:
        self.capacity = capacity
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.actions = np.zeros(capacity, np.int64)
        self.rewards = np.zeros(capacity, np.float32)
        self.dones = np.zeros(capacity, np.float32)
        self.next_mask = np.zeros((capacity, n_actions), bool)
        self.pos = 0
        self.size = 0

    def add(self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, next_obs: np.ndarray,
            dones: np.ndarray, next_mask: np.ndarray) -> None:
        idx = (self.pos + np.arange(len(obs))) % self.capacity
        self.obs[idx], self.actions[idx], self.rewards[idx] = obs, actions, rewards
        self.next_obs[idx], self.dones[idx], self.next_mask[idx] = next_obs, dones, next_mask
        self.pos = int((self.pos + len(obs)) % self.capacity)
        self.size = min(self.size + len(obs), self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator, k: int | None = None) -> tuple[torch.Tensor, ...]:
        """A uniform minibatch (with replacement); with `k`, k minibatches stacked on a leading axis
        (drawn at once for a burst of updates on an unchanged buffer)."""
        i = rng.integers(0, self.size, batch_size if k is None else (k, batch_size))
        return tuple(torch.from_numpy(x[i]) for x in (self.obs, self.actions, self.rewards, self.next_obs,
                                                      self.dones, self.next_mask))


# --------------------------------------------------------------------------- one update

def td_update(net: QNetwork, target: QNetwork, opt: torch.optim.Optimizer, batch: tuple[torch.Tensor, ...],
              cfg: DQNConfig, expert_actions: torch.Tensor | None = None) -> float:
    """One gradient step on the TD error of a minibatch (plus the margin term when the expert's
    actions on its states are given); returns the loss."""
    obs, actions, rewards, next_obs, dones, next_mask = batch
    with torch.no_grad():
        q_next = target(next_obs)
        if cfg.masked:
            q_next = q_next.masked_fill(~next_mask, float("-inf"))
        y = rewards + cfg.gamma * (1.0 - dones) * q_next.max(dim=1).values
    q_all = net(obs)
    q = q_all.gather(1, actions[:, None]).squeeze(1)
    loss = F.mse_loss(q, y) if cfg.loss == "mse" else F.smooth_l1_loss(q, y)
    if expert_actions is not None:
        margins = torch.full_like(q_all, cfg.margin).scatter_(1, expert_actions[:, None], 0.0)
        q_expert = q_all.gather(1, expert_actions[:, None]).squeeze(1)
        loss = loss + cfg.margin_weight * ((q_all + margins).max(dim=1).values - q_expert).mean()
    opt.zero_grad()
    loss.backward()
    if cfg.max_grad_norm:
        torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.max_grad_norm)
    opt.step()
    return float(loss.item())


# --------------------------------------------------------------------------- training loop

@dataclass
class DQNResult:
    """What a run produced: the trained network, metric windows, per-episode records, evaluations."""

    net: QNetwork
    windows: list[dict[str, Any]]
    episodes: dict[str, np.ndarray]
    initial_eval: dict[str, float]
    value_offset: float | None
    wall_time_s: float
    transitions: int
    updates: int


class _Window:
    """Accumulates one metrics window (episodes, steps, losses)."""

    def __init__(self) -> None:
        self.losses: list[float] = []
        self.illegal = self.steps = self.agree = self.agree_n = 0

    def row(self, returns: list[float], successes: list[bool], turns: list[int]) -> dict[str, Any]:
        return {"loss": float(np.mean(self.losses)) if self.losses else None,
                "reward": float(np.mean(returns)), "success": float(np.mean(successes)),
                "turns": float(np.mean(turns)), "illegal": self.illegal / max(self.steps, 1),
                "expert_agreement": self.agree / self.agree_n if self.agree_n else None}


def initial_network(cfg: DQNConfig, obs_dim: int, init: QNetwork | None) -> QNetwork:
    """The policy network: a copy of `init` (checkpoint) or fresh random weights (seeded)."""
    torch.manual_seed(cfg.seed)
    if (cfg.init == "checkpoint") != (init is not None):
        raise ValueError(f"init={cfg.init!r} needs {'an' if cfg.init == 'checkpoint' else 'no'} initial network")
    if init is not None:
        net = copy.deepcopy(init)
    else:
        net = QNetwork(QNetConfig(obs_dim, N_ACTIONS, cfg.hidden1, cfg.hidden2, cfg.dropout))
    return net.train()


@torch.no_grad()
def rescale_outputs(net: QNetwork, scale: float, offset: float) -> None:
    """q <- scale * q + offset, in place, through the output layer (greedy actions unchanged)."""
    out = [m for m in net.modules() if isinstance(m, torch.nn.Linear)][-1]
    out.weight.mul_(scale)
    out.bias.mul_(scale).add_(offset)


def masks_of(obs: np.ndarray, codec: ObsCodec) -> np.ndarray:
    """Legal-action masks [B, 9] of observations (from the state block)."""
    return LEGAL_BY_STATE[codec.fields(obs).state_index]


def epsilon_greedy(greedy: np.ndarray, mask: np.ndarray, epsilon: float, masked: bool,
                   rng: np.random.Generator) -> np.ndarray:
    """With probability epsilon per row a uniform action (among the legal ones if `masked`),
    else the greedy one."""
    n = len(greedy)
    if masked:
        k = (rng.random(n) * mask.sum(1)).astype(np.int64)
        random_a = np.argmax(np.cumsum(mask, axis=1) > k[:, None], axis=1)
    else:
        random_a = rng.integers(0, N_ACTIONS, n)
    return np.where(rng.random(n) < epsilon, random_a, greedy)


def train_dqn(cfg: DQNConfig, init: QNetwork | None = None, user: UserPolicy | None = None,
              inventory: Inventory | None = None, expert: CorpusExpert | None = None,
              checkpoint: Callable[[int, QNetwork], None] | None = None, progress: bool = False) -> DQNResult:
    """Train; `checkpoint(episode, net)` is called every `checkpoint_every` episodes and at the end.
    With `expert`, each window reports how often the greedy action equals the corpus expert's, and
    a `margin_weight` > 0 adds the large-margin term towards its actions (module docstring)."""
    start = time.perf_counter()
    margin = cfg.margin_weight > 0
    if margin and expert is None:
        raise ValueError("margin_weight > 0 needs the corpus expert")
    inv = inventory or Inventory()
    layout = ObservationLayout(inv)
    codec = ObsCodec(layout)
    torch.set_num_threads(1)
    net = initial_network(cfg, layout.size, init)
    if net.cfg.obs_dim != layout.size or net.cfg.n_actions != N_ACTIONS:
        raise ValueError("the initial network does not fit this observation / action space")
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, fused=True)
    rng = np.random.default_rng(cfg.seed)
    buf = ReplayBuffer(cfg.buffer_size, layout.size)
    env = BatchedFindTaskEnv(cfg.n_envs, cfg.env, inv, user, autoreset=True)
    eval_env = BatchedFindTaskEnv(cfg.eval_episodes, cfg.env, inv, user, autoreset=False)
    eval_seed = EVAL_SEED_OFFSET + 7919 * cfg.seed + 1

    def evaluate() -> dict[str, float]:
        return evaluate_policy(QPolicy(net, masked=cfg.masked), eval_env, eval_seed).as_dict("eval_")

    initial_eval = evaluate()
    offset = None
    if cfg.init == "checkpoint":
        offset = cfg.value_offset if cfg.value_offset is not None else initial_eval["eval_reward"]
        rescale_outputs(net, cfg.logit_scale, offset)
    target = copy.deepcopy(net).eval()
    obs, info = env.reset(seed=int(rng.integers(2**31)))
    mask = info["action_mask"].astype(bool)
    n = cfg.n_envs
    ep_ret, ep_len = np.zeros(n), np.zeros(n, np.int64)
    rec_ret: list[float] = []
    rec_success: list[bool] = []
    rec_turns: list[int] = []
    windows: list[dict[str, Any]] = []
    win = _Window()
    transitions = updates = 0
    step_credit = 0.0

    def update(k: int) -> None:
        """k gradient steps (none before learning_starts), their minibatches drawn at once."""
        nonlocal updates
        if buf.size >= max(cfg.learning_starts, cfg.batch_size):
            batches = buf.sample(cfg.batch_size, rng, k)
            for j in range(k):
                batch = tuple(x[j] for x in batches)
                guide = None
                if margin:
                    guide = torch.as_tensor(expert.act(batch[0].numpy()), dtype=torch.int64)
                win.losses.append(td_update(net, target, opt, batch, cfg, guide))
            updates += k

    bar = tqdm(total=cfg.episodes, desc="dqn", unit="episode", disable=not progress)
    while len(rec_ret) < cfg.episodes:
        finished = len(rec_ret)
        greedy = net.greedy(obs, mask if cfg.masked else None)
        if expert is not None:
            win.agree += int((greedy == expert.act(obs)).sum())
            win.agree_n += n
        actions = epsilon_greedy(greedy, mask, cfg.epsilon(finished), cfg.masked, rng)
        next_obs, rewards, term, trunc, info = env.step(actions)
        final_obs = info["final_obs"]
        buf.add(obs, actions, rewards, final_obs, term, masks_of(final_obs, codec))
        transitions += n
        win.illegal += int(info["illegal"].sum())
        win.steps += n
        ep_ret += rewards
        ep_len += 1
        for i in np.flatnonzero(term | trunc):
            rec_ret.append(float(ep_ret[i]))
            rec_success.append(bool(term[i]))
            rec_turns.append(int(ep_len[i]))
        done = term | trunc
        ep_ret[done], ep_len[done] = 0.0, 0
        obs, mask = next_obs, info["action_mask"].astype(bool)

        if cfg.train_every_steps:  # alternative: one update per train_every_steps transitions
            step_credit += n / cfg.train_every_steps
            if step_credit >= 1:
                update(int(step_credit))
                step_credit -= int(step_credit)
            if transitions // cfg.target_sync_steps > (transitions - n) // cfg.target_sync_steps:
                target.load_state_dict(net.state_dict())
        now = min(len(rec_ret), cfg.episodes)
        for ep in range(finished + 1, now + 1):  # episode-count events, in order
            if cfg.train_every_episodes and ep % cfg.train_every_episodes == 0:
                update(cfg.gradient_steps)
            if cfg.target_sync_episodes and ep % cfg.target_sync_episodes == 0:
                target.load_state_dict(net.state_dict())
            if ep % cfg.log_every == 0 or ep == cfg.episodes:
                lo = windows[-1]["episode"] if windows else 0
                row = {"episode": ep, "transitions": transitions, "updates": updates,
                       "epsilon": cfg.epsilon(ep),
                       **win.row(rec_ret[lo:ep], rec_success[lo:ep], rec_turns[lo:ep]), "buffer": buf.size}
                is_eval = ep == cfg.episodes or (cfg.eval_every and ep % cfg.eval_every == 0)
                row.update(evaluate() if is_eval else dict.fromkeys(WINDOW_COLUMNS[-4:]))
                windows.append(row)
                win = _Window()
                bar.set_postfix(success=f"{row['success']:.2f}", reward=f"{row['reward']:.1f}")
            if checkpoint is not None and ((cfg.checkpoint_every and ep % cfg.checkpoint_every == 0)
                                           or ep == cfg.episodes):
                checkpoint(ep, net)
        bar.update(now - finished)
    bar.close()
    net.eval()
    episodes = {"reward": np.array(rec_ret[:cfg.episodes]), "success": np.array(rec_success[:cfg.episodes]),
                "turns": np.array(rec_turns[:cfg.episodes])}
    return DQNResult(net, windows, episodes, initial_eval, offset, time.perf_counter() - start, transitions, updates)


def save_run(result: DQNResult, cfg: DQNConfig, out: Path, meta: dict[str, Any] | None = None) -> None:
    """metrics.json / metrics.csv (windows) and episodes.csv (one row per dialogue) into `out`."""
    summary = {"wall_time_s": round(result.wall_time_s, 3), "transitions": result.transitions,
               "updates": result.updates, "initial_eval": result.initial_eval, "value_offset": result.value_offset}
    write_history(result.windows, out, {"algo": "dqn", **(meta or {}), **summary,
                                        "config": dataclasses.asdict(cfg)})
    ep = result.episodes
    rows = [{"episode": i + 1, "reward": float(ep["reward"][i]), "success": bool(ep["success"][i]),
             "turns": int(ep["turns"][i])} for i in range(len(ep["reward"]))]
    write_csv(rows, out / "episodes.csv")
