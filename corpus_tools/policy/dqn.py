"""DQN for the HEL interaction manager (Mnih et al. 2013), one readable file in CleanRL's manner.

TD targets from a frozen target network, squared-error or Huber loss, and optionally DQfD's
large-margin term towards the corpus expert (the `paper` preset uses it: without it the warm start
collapses in the first optimisation phase); epsilon-greedy rollouts on `BatchedFindTaskEnv`. A
DAgger checkpoint's logits are first rescaled to the scale of returns. Presets paper, alternative
and cold (`DQNConfig`); the equations, schedules and why: docs/ARCHITECTURE.md, "DQN".
"""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

from corpus_tools.core.progress import progress_bar
from corpus_tools.core.config import Inventory
from corpus_tools.core.spec import N_ACTIONS
from corpus_tools.core.tables import write_csv
from corpus_tools.dialogue.features import ObservationLayout
from corpus_tools.env.find_task import BatchedFindTaskEnv
from corpus_tools.env.rollout import EpisodeTally, Observer, Step, rollout
from corpus_tools.policy.history import EVAL_SEED_OFFSET, write_history
from corpus_tools.policy.policies import (
    LEGAL_BY_STATE,
    CorpusExpert,
    ObsCodec,
    QPolicy,
    evaluate_in_groups,
    evaluate_policy,
)
from corpus_tools.policy.qnet import (
    QNetConfig,
    QNetTrainer,
    QNetwork,
    step_numerics,
)
from corpus_tools.policy.settings import DQNConfig
from corpus_tools.simulator.usermodel import UserPolicy

#: steps of a burst whose dropout masks are drawn together (`QNetwork.dropout_mask_chunks`): they stay in cache
MASK_PIECE_STEPS = 16
WINDOW_COLUMNS = ("episode", "transitions", "updates", "epsilon", "loss", "reward", "success", "turns",
                  "illegal", "expert_agreement", "buffer", "eval_success", "eval_turns", "eval_reward",
                  "eval_illegal")


# --------------------------------------------------------------------------- replay memory

class Batch(NamedTuple):
    """Transitions (s, a, r, s', done, legal(s'), a_E) as tensors, a_E the corpus expert's action on s
    (0 in a run without the expert); one row each, or [k, B] for k minibatches."""

    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    next_obs: torch.Tensor
    dones: torch.Tensor
    next_mask: torch.Tensor
    expert_actions: torch.Tensor


class ReplayBuffer:
    """Preallocated torch ring buffers of (s, a, r, s', done, legal(s'), a_E); the oldest transitions
    are replaced first. Minibatches are uniform index draws (with replacement) from a seeded
    generator. a_E is stored with the transition: the rollouts query the expert on every visited
    state anyway (for the agreement metric), so the margin term needs no second query.

    `next_value` keeps max_a' q_target(s', a') of the rows the current target network has valued
    (`valued`; `burst_targets` fills it): the target stays the same for several bursts, which
    draw mostly the same rows. Adding a transition and `forget_next_values` (at each target copy)
    clear it."""

    def __init__(self, capacity: int, obs_dim: int, n_actions: int = N_ACTIONS) -> None:
        self.capacity = capacity
        self.data = Batch(torch.zeros(capacity, obs_dim), torch.zeros(capacity, dtype=torch.int64),
                          torch.zeros(capacity), torch.zeros(capacity, obs_dim), torch.zeros(capacity),
                          torch.zeros(capacity, n_actions, dtype=torch.bool), torch.zeros(capacity, dtype=torch.int64))
        self.next_value = torch.zeros(capacity)
        self.valued = torch.zeros(capacity, dtype=torch.bool)
        self.pos = 0
        self.size = 0

    def add(self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, next_obs: np.ndarray,
            dones: np.ndarray, next_mask: np.ndarray, expert_actions: np.ndarray | None = None) -> None:
        """Append transitions given as numpy arrays (one row each)."""
        idx = torch.from_numpy((self.pos + np.arange(len(obs))) % self.capacity)
        if expert_actions is None:
            expert_actions = np.zeros(len(obs), np.int64)
        columns = (obs, actions, rewards, next_obs, dones, next_mask, expert_actions)
        for store, x in zip(self.data, columns, strict=True):
            store[idx] = torch.as_tensor(np.asarray(x), dtype=store.dtype)
        self.valued[idx] = False
        self.pos = int((self.pos + len(obs)) % self.capacity)
        self.size = min(self.size + len(obs), self.capacity)

    def forget_next_values(self) -> None:
        """The target network changed: no row's `next_value` holds any more."""
        self.valued.zero_()

    def draw(self, batch_size: int, gen: torch.Generator, k: int = 1) -> torch.Tensor:
        """Row indices of k minibatches [k, batch_size] (drawn at once for a burst of updates on an
        unchanged buffer)."""
        return torch.randint(self.size, (k, batch_size), generator=gen)

    def rows(self, i: torch.Tensor) -> Batch:
        """The transitions at indices `i` (any shape)."""
        return Batch(*(gather(x, i) for x in self.data))


def gather(x: torch.Tensor, i: torch.Tensor) -> torch.Tensor:
    """x[i] for indices i of any shape into the rows of x, by index_select: several times faster than
    advanced indexing for the 64,000 rows of a burst."""
    return x.index_select(0, i.reshape(-1)).view(*i.shape, *x.shape[1:])


# --------------------------------------------------------------------------- updates

@torch.no_grad()
def next_values(target: QNetwork, next_obs: torch.Tensor, next_mask: torch.Tensor, cfg: DQNConfig) -> torch.Tensor:
    """max_a' q_target(s', a') of every row (a' legal only if `masked`)."""
    q_next = target(next_obs)
    if cfg.masked:
        q_next = q_next.masked_fill(~next_mask, float("-inf"))
    return q_next.max(dim=-1).values


def td_targets(target: QNetwork, batch: Batch, cfg: DQNConfig) -> torch.Tensor:
    """y = r + gamma * (1 - done) * max_a' q_target(s', a') (a' legal only if `masked`) of every
    transition in `batch` at once: the target network is frozen during a burst of updates."""
    return batch.rewards + cfg.gamma * (1.0 - batch.dones) * next_values(target, batch.next_obs, batch.next_mask, cfg)


def td_losses(q: torch.Tensor, actions: torch.Tensor, y: torch.Tensor, cfg: DQNConfig,
              expert_actions: torch.Tensor | None = None) -> torch.Tensor:
    """The loss of each minibatch ([k] from outputs q [k, B, A], actions [k, B], targets y [k, B]):
    TD error (squared or Huber) plus the margin term when the expert's actions on its states are
    given (docs/ARCHITECTURE.md, "DQN")."""
    err = q.gather(-1, actions[..., None]).squeeze(-1) - y
    if cfg.loss == "mse":
        loss = err.square().mean(-1)
    else:
        loss = torch.where(err.abs() < 1, 0.5 * err.square(), err.abs() - 0.5).mean(-1)
    if expert_actions is not None:
        margins = torch.full_like(q, cfg.margin).scatter_(-1, expert_actions[..., None], 0.0)
        q_expert = q.gather(-1, expert_actions[..., None]).squeeze(-1)
        loss = loss + cfg.margin_weight * ((q + margins).max(dim=-1).values - q_expert).mean(-1)
    return loss


def burst_targets(target: QNetwork, buf: ReplayBuffer, i: torch.Tensor, cfg: DQNConfig) -> torch.Tensor:
    """`td_targets` of the transitions at indices `i` ([k, B]) from `target`, the network whose
    values the buffer's `next_value` holds: each distinct row's max_a' q_target(s', a') is computed
    once, and only if the buffer does not hold it yet (a burst of K = 500 minibatches of 128 draws
    64,000 rows from at most 50,000, `buffer_size`; the next bursts of the same target draw mostly
    the same rows again)."""
    distinct, where = torch.unique(i, return_inverse=True)
    new = distinct[~buf.valued[distinct]]
    if len(new):
        buf.next_value[new] = next_values(target, gather(buf.data.next_obs, new), gather(buf.data.next_mask, new), cfg)
        buf.valued[new] = True
    rewards, dones = gather(buf.data.rewards, distinct), gather(buf.data.dones, distinct)
    return (rewards + cfg.gamma * (1.0 - dones) * gather(buf.next_value, distinct))[where]


def td_updates(trainer: QNetTrainer, obs: torch.Tensor, actions: torch.Tensor, y: torch.Tensor, cfg: DQNConfig,
               rng: np.random.Generator, expert_actions: torch.Tensor | None = None) -> torch.Tensor:
    """One gradient step per minibatch (obs [k, B, obs_dim], actions [k, B], TD targets y [k, B]), in
    order, with the dropout masks of all k drawn from `rng` at once; returns the k losses
    (`td_losses` of the outputs the steps saw) as a tensor, read by the caller once per metrics
    window, not per step.

    ∂loss/∂q of one minibatch, written out for `QNetTrainer.step` (numpy, on zero-copy views of the
    tensors): on the taken action's column 2 (q - y) / B (squared error) or clamp(q - y, -1, 1) / B
    (Huber); with the margin term, plus margin_weight / B at argmax_a [q + margin (a != a_E)] and
    minus margin_weight / B at a_E."""
    k, b = y.shape
    pieces = trainer.net.dropout_mask_chunks((k, b), rng, MASK_PIECE_STEPS)
    step_masks = ((m1, m2) for drop1, drop2 in pieces for m1, m2 in zip(drop1, drop2, strict=True))
    x, y_col = obs.numpy(), y.numpy()[..., None]
    # the constant factors of ∂loss/∂q of every step, set up at once
    slope = (2.0 if cfg.loss == "mse" else 1.0) / b
    taken = np.zeros((k, b, N_ACTIONS), np.float32)
    np.put_along_axis(taken, actions.numpy()[..., None], np.float32(slope), -1)
    if expert_actions is not None:
        a_e = expert_actions.numpy()[..., None]
        margins = np.full((k, b, N_ACTIONS), cfg.margin, np.float32)
        np.put_along_axis(margins, a_e, 0.0, -1)
        to_expert = np.zeros((k, b, N_ACTIONS), np.float32)
        np.put_along_axis(to_expert, a_e, np.float32(-cfg.margin_weight / b), -1)
        to_best, row_start = np.float32(cfg.margin_weight / b), np.arange(b) * N_ACTIONS
    q = np.empty((k, b, N_ACTIONS), np.float32)  # every step's outputs, for the losses
    dq, scored = np.empty((b, N_ACTIONS), np.float32), np.empty((b, N_ACTIONS), np.float32)
    with step_numerics():
        for j, masks in enumerate(step_masks):
            q_j = trainer.forward(x[j], masks, out=q[j])
            np.subtract(q_j, y_col[j], out=dq)
            if cfg.loss == "huber":
                np.clip(dq, -1.0, 1.0, out=dq)
            dq *= taken[j]
            if expert_actions is not None:
                dq += to_expert[j]
                np.add(q_j, margins[j], out=scored)
                dq.reshape(-1)[row_start + scored.argmax(1)] += to_best
            trainer.step(dq)
    return td_losses(torch.from_numpy(q), actions, y, cfg, expert_actions)


# --------------------------------------------------------------------------- training loop

@dataclass
class DQNResult:
    """What a run produced: the network it outputs (`DQNConfig.keep`) and the episode it was taken
    at, metric windows, per-episode records, evaluations."""

    net: QNetwork
    kept_episode: int
    windows: list[dict[str, Any]]
    episodes: dict[str, np.ndarray]
    initial_eval: dict[str, float]
    value_offset: float | None
    wall_time_s: float
    transitions: int
    updates: int


class _Episodes:
    """Per-episode records in episode order: return, success, turns, illegal actions, and turns whose
    greedy action equals the corpus expert's."""

    FIELDS = ("reward", "success", "turns", "illegal", "agree")

    def __init__(self) -> None:
        self.columns: dict[str, list[Any]] = {k: [] for k in self.FIELDS}

    def __len__(self) -> int:
        return len(self.columns["reward"])

    def add(self, rows: np.ndarray, **values: np.ndarray) -> None:
        for k in self.FIELDS:
            self.columns[k].extend(values[k][rows].tolist())

    def window(self, lo: int, hi: int, with_expert: bool) -> dict[str, Any]:
        """Means over episodes lo .. hi - 1; illegal and agreement as shares of their turns."""
        c = {k: np.asarray(v[lo:hi]) for k, v in self.columns.items()}
        steps = max(int(c["turns"].sum()), 1)
        return {"reward": float(c["reward"].mean()), "success": float(c["success"].mean()),
                "turns": float(c["turns"].mean()), "illegal": float(c["illegal"].sum()) / steps,
                "expert_agreement": float(c["agree"].sum()) / steps if with_expert else None}

    def arrays(self, n: int) -> dict[str, np.ndarray]:
        return {k: np.array(self.columns[k][:n]) for k in ("reward", "success", "turns")}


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


def epsilon_greedy(greedy: np.ndarray, mask: np.ndarray, epsilon: float | np.ndarray, masked: bool,
                   rng: np.random.Generator) -> np.ndarray:
    """With probability epsilon per row (a scalar, or one per row) a uniform action (among the legal
    ones if `masked`), else the greedy one."""
    n = len(greedy)
    if masked:
        k = (rng.random(n) * mask.sum(1)).astype(np.int64)
        random_a = np.argmax(np.cumsum(mask, axis=1) > k[:, None], axis=1)
    else:
        random_a = rng.integers(0, N_ACTIONS, n)
    return np.where(rng.random(n) < epsilon, random_a, greedy)


class DQNRun:
    """One training run, CleanRL's loop in named steps: `collect_phase` / `collect_stepped` play
    dialogues (the rollout engine) epsilon-greedily and `store` their transitions, `optimise`
    runs a burst of TD updates, `copy_target` syncs the target network, `episodes_ended` fires
    the per-episode events in order, `train` is the whole run (the greedy evaluations of the
    kept windows' networks run together after the last episode)."""

    def __init__(self, cfg: DQNConfig, init: QNetwork | None = None, user: UserPolicy | None = None,
                 inventory: Inventory | None = None, expert: CorpusExpert | None = None,
                 checkpoint: Callable[[int, QNetwork], None] | None = None) -> None:
        self.start = time.perf_counter()
        self.margin = cfg.margin_weight > 0
        if self.margin and expert is None:
            raise ValueError("margin_weight > 0 needs the corpus expert")
        self.cfg, self.user, self.expert, self.checkpoint = cfg, user, expert, checkpoint
        self.inv = inventory or Inventory()
        layout = ObservationLayout(self.inv)
        self.codec = ObsCodec(layout)
        torch.set_num_threads(1)
        self.net = net = initial_network(cfg, layout.size, init)
        if net.cfg.obs_dim != layout.size or net.cfg.n_actions != N_ACTIONS:
            raise ValueError("the initial network does not fit this observation / action space")
        self.rng = np.random.default_rng(cfg.seed)  # environment seeds and exploration
        self.gen = torch.Generator().manual_seed(cfg.seed)  # replay minibatches
        self.drop_rng = np.random.default_rng([cfg.seed, 1])  # dropout masks
        self.buf = ReplayBuffer(cfg.buffer_size, layout.size)
        self.eval_seed = EVAL_SEED_OFFSET + 7919 * cfg.seed + 1
        eval_env = BatchedFindTaskEnv(cfg.eval_episodes, cfg.env, self.inv, user, autoreset=False)
        self.initial_eval = evaluate_policy(QPolicy(net, masked=cfg.masked), eval_env, self.eval_seed).as_dict("eval_")
        self.offset: float | None = None
        if cfg.init == "checkpoint":  # q0 = logit_scale * logits + value_offset (docs/ARCHITECTURE.md, "DQN")
            self.offset = cfg.value_offset if cfg.value_offset is not None else self.initial_eval["eval_reward"]
            rescale_outputs(net, cfg.logit_scale, self.offset)
        self.target = copy.deepcopy(net).eval()
        self.trainer = QNetTrainer(net, cfg.lr, cfg.max_grad_norm)
        self.records = _Episodes()
        self.windows: list[dict[str, Any]] = []
        self.evaluated: list[tuple[dict[str, Any], QNetwork]] = []  # (window row, its network), evaluated at the end
        self.losses: list[torch.Tensor] = []  # of the current window, read when it is logged
        self.transitions = self.updates = 0
        self.envs: dict[int, BatchedFindTaskEnv] = {}  # the phases' envs by size
        self.bar: Any = None

    # ------------------------------------------------------------------ acting and memory
    def act(self, obs: np.ndarray, mask: np.ndarray, epsilon: float | np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """a = argmax_a q(s, a) (legal a only if `masked`), replaced by a uniform action with
        probability epsilon; also whether the greedy action equals the expert's, and the expert's."""
        greedy = self.net.greedy(obs, mask if self.cfg.masked else None)
        labels = self.expert.act(obs) if self.expert is not None else None
        agree = greedy == labels if labels is not None else np.zeros(len(obs), bool)
        return epsilon_greedy(greedy, mask, epsilon, self.cfg.masked, self.rng), agree, labels

    def store(self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, next_obs: np.ndarray,
              success: np.ndarray, labels: np.ndarray | None) -> None:
        """(s, a, r, s', done = success, legal(s'), a_E) into the replay memory."""
        self.buf.add(obs, actions, rewards, next_obs, success, masks_of(next_obs, self.codec), labels)
        self.transitions += len(obs)

    # ------------------------------------------------------------------ learning
    def optimise(self, k: int) -> None:
        """k gradient steps (none before learning_starts) on minibatches drawn at once: TD targets
        y = r + gamma * (1 - done) * max_a' q_target(s', a') (`burst_targets`), loss
        L(q(s, a) - y) [+ the margin term towards a_E] (`td_updates`)."""
        cfg, buf = self.cfg, self.buf
        if buf.size < max(cfg.learning_starts, cfg.batch_size):
            return
        i = buf.draw(cfg.batch_size, self.gen, k)
        guide = gather(buf.data.expert_actions, i) if self.margin else None
        y = burst_targets(self.target, buf, i, cfg)
        self.losses.append(td_updates(self.trainer, gather(buf.data.obs, i), gather(buf.data.actions, i), y, cfg,
                                      self.drop_rng, guide))
        self.updates += k

    def copy_target(self) -> None:
        """target <- net; the buffer's kept next-state values were the old target's."""
        self.target.load_state_dict(self.net.state_dict())
        self.buf.forget_next_values()

    def episodes_ended(self, before: int, now: int) -> None:
        """The episode-count events of episodes before+1 .. now, in order: optimisation, target copy,
        metrics window (+ evaluation), checkpoint."""
        cfg = self.cfg
        for ep in range(before + 1, now + 1):
            if cfg.train_every_episodes and ep % cfg.train_every_episodes == 0:
                self.optimise(cfg.gradient_steps)
            if cfg.target_sync_episodes and ep % cfg.target_sync_episodes == 0:
                self.copy_target()
            if ep % cfg.log_every == 0 or ep == cfg.episodes:
                self.log_window(ep)
            if self.checkpoint is not None and ((cfg.checkpoint_every and ep % cfg.checkpoint_every == 0)
                                                or ep == cfg.episodes):
                self.checkpoint(ep, self.net)
        self.bar.update(now - before)

    def log_window(self, ep: int) -> None:
        """The metrics window ending at episode `ep`; its network is kept for the deferred evaluation
        on evaluation episodes (and the last one)."""
        cfg = self.cfg
        lo = self.windows[-1]["episode"] if self.windows else 0
        loss = float(torch.cat(self.losses).mean()) if self.losses else None
        self.losses.clear()
        row = {"episode": ep, "transitions": self.transitions, "updates": self.updates,
               "epsilon": float(cfg.epsilon(ep)), "loss": loss,
               **self.records.window(lo, ep, self.expert is not None), "buffer": self.buf.size}
        row.update(dict.fromkeys(WINDOW_COLUMNS[-4:]))
        if ep == cfg.episodes or (cfg.eval_every and ep % cfg.eval_every == 0):
            self.evaluated.append((row, copy.deepcopy(self.net).eval()))
        self.windows.append(row)
        self.bar.set_postfix(success=f"{row['success']:.2f}", reward=f"{row['reward']:.1f}")

    # ------------------------------------------------------------------ collecting
    def collect_phase(self, first: int, n: int) -> None:
        """Episodes first .. first + n - 1 played together to the end (the policy is fixed until
        the next optimisation); episode e explores with epsilon(e)."""
        if n not in self.envs:
            self.envs[n] = BatchedFindTaskEnv(n, self.cfg.env, self.inv, self.user, autoreset=False)
        phase = _Phase(self, self.cfg.epsilon(first + np.arange(n)), n)
        rollout(self.envs[n], phase.act, [phase], seed=int(self.rng.integers(2**31)))
        t = phase.tally
        self.records.add(np.arange(n), reward=t.reward, success=t.success, turns=t.turns, illegal=t.illegal,
                         agree=phase.agree)

    def collect_stepped(self) -> None:
        """The per-step schedule: n_envs dialogues with autoreset until `episodes` have ended, one
        update per train_every_steps transitions, a target copy every target_sync_steps; episodes
        counted in the order they end."""
        cfg = self.cfg
        env = BatchedFindTaskEnv(cfg.n_envs, cfg.env, self.inv, self.user, autoreset=True)
        stepped = _Stepped(self, cfg.n_envs)
        rollout(env, stepped.act, [stepped], seed=int(self.rng.integers(2**31)),
                until=lambda: len(self.records) >= cfg.episodes)

    # ------------------------------------------------------------------ the run
    def train(self, progress: bool = False) -> DQNResult:
        """Collect and learn until `episodes` dialogues have ended, then evaluate the kept networks."""
        cfg = self.cfg
        self.bar = progress_bar(total=cfg.episodes, desc="dqn", unit="episode", enabled=progress)
        if cfg.train_every_episodes:
            while len(self.records) < cfg.episodes:
                before = len(self.records)
                self.collect_phase(before, min(cfg.train_every_episodes, cfg.episodes - before))
                self.episodes_ended(before, len(self.records))
        else:
            self.collect_stepped()
        self.bar.close()
        evals = evaluate_in_groups([QPolicy(s, masked=cfg.masked) for _, s in self.evaluated], cfg.eval_episodes,
                                   cfg.env, self.inv, self.user, self.eval_seed)
        for (row, _), ev in zip(self.evaluated, evals, strict=True):
            row.update(ev.as_dict("eval_"))
        self.net.eval()
        kept_row, kept = self.evaluated[-1][0], self.net  # the last window is always evaluated
        if cfg.keep == "best":
            kept_row, kept = max(reversed(self.evaluated), key=lambda rn: rn[0]["eval_reward"])
        return DQNResult(kept, int(kept_row["episode"]), self.windows, self.records.arrays(cfg.episodes),
                         self.initial_eval, self.offset,
                         time.perf_counter() - self.start, self.transitions, self.updates)


class _Phase(Observer):
    """One optimisation phase's dialogues (`rollout` actor and observer, no autoreset): the running
    slots act with their episodes' epsilon, their transitions enter the replay memory turn by turn."""

    def __init__(self, run: DQNRun, epsilon: np.ndarray, n: int) -> None:
        self.run, self.epsilon = run, epsilon
        self.tally = EpisodeTally(n)
        self.agree = np.zeros(n, np.int64)

    def act(self, obs: np.ndarray, info: dict[str, Any], rows: np.ndarray) -> np.ndarray:
        a, agreed, self.labels = self.run.act(obs[rows], info["action_mask"][rows].astype(bool), self.epsilon[rows])
        self.agree[rows] += agreed
        actions = np.zeros(len(obs), np.int64)
        actions[rows] = a
        return actions

    def on_step(self, step: Step) -> None:
        rows = step.rows
        self.run.store(step.obs[rows], step.actions[rows], step.reward[rows], step.next_obs[rows],
                       step.terminated[rows], self.labels)
        self.tally.on_step(step)


class _Stepped(Observer):
    """The per-step schedule's dialogues (`rollout` actor and observer, autoreset): every slot acts
    with the epsilon of the episodes ended so far; after each step the transitions are stored (s' =
    the step's own last observation), ended episodes recorded, and updates, target copies and the
    episode events run."""

    def __init__(self, run: DQNRun, n: int) -> None:
        self.run = run
        self.ret = np.zeros(n)
        self.turns, self.illegal, self.agree = (np.zeros(n, np.int64) for _ in range(3))
        self.credit = 0.0

    def act(self, obs: np.ndarray, info: dict[str, Any], rows: np.ndarray) -> np.ndarray:
        self.before = len(self.run.records)
        a, self.agreed, self.labels = self.run.act(obs, info["action_mask"].astype(bool),
                                                   self.run.cfg.epsilon(self.before))
        return a

    def on_step(self, step: Step) -> None:
        run, cfg, n = self.run, self.run.cfg, len(step.actions)
        run.store(step.obs, step.actions, step.reward, step.next_info["final_obs"], step.terminated, self.labels)
        self.ret += step.reward
        self.turns += 1
        self.illegal += step.next_info["illegal"]
        self.agree += self.agreed
        done = np.flatnonzero(step.terminated | step.truncated)
        run.records.add(done, reward=self.ret, success=step.terminated, turns=self.turns, illegal=self.illegal,
                        agree=self.agree)
        for x in (self.ret, self.turns, self.illegal, self.agree):
            x[done] = 0
        self.credit += n / cfg.train_every_steps
        if self.credit >= 1:
            run.optimise(int(self.credit))
            self.credit -= int(self.credit)
        if run.transitions // cfg.target_sync_steps > (run.transitions - n) // cfg.target_sync_steps:
            run.copy_target()
        run.episodes_ended(self.before, min(len(run.records), cfg.episodes))


def train_dqn(cfg: DQNConfig, init: QNetwork | None = None, user: UserPolicy | None = None,
              inventory: Inventory | None = None, expert: CorpusExpert | None = None,
              checkpoint: Callable[[int, QNetwork], None] | None = None, progress: bool = False) -> DQNResult:
    """Train (`DQNRun`); `checkpoint(episode, net)` is called every `checkpoint_every` episodes and at
    the end. With `expert`, each window reports how often the greedy action equals the corpus
    expert's, and a `margin_weight` > 0 adds the large-margin term towards its actions (module
    docstring)."""
    return DQNRun(cfg, init, user, inventory, expert, checkpoint).train(progress)


def save_run(result: DQNResult, cfg: DQNConfig, out: Path, meta: dict[str, Any] | None = None) -> None:
    """metrics.json / metrics.csv (windows) and episodes.csv (one row per dialogue) into `out`."""
    summary = {"wall_time_s": round(result.wall_time_s, 3), "transitions": result.transitions,
               "updates": result.updates, "initial_eval": result.initial_eval, "value_offset": result.value_offset,
               "kept_episode": result.kept_episode}
    write_history(result.windows, out, {"algo": "dqn", **(meta or {}), **summary,
                                        "config": dataclasses.asdict(cfg)})
    ep = result.episodes
    rows = [{"episode": i + 1, "reward": float(ep["reward"][i]), "success": bool(ep["success"][i]),
             "turns": int(ep["turns"][i])} for i in range(len(ep["reward"]))]
    write_csv(rows, out / "episodes.csv")
