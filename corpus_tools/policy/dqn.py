"""DQN for the HEL interaction manager (Mnih et al. 2013), one readable file in CleanRL's manner.

    y      = r + gamma * (1 - done) * max_a' q_target(s', a')      (a' over legal actions if `masked`)
    loss   = mean( L(q(s, a) - y) )      L = squared error (paper preset) or Huber (alternative)
           + margin_weight * mean( max_a [q(s, a) + margin * (a != a_E)] - q(s, a_E) )
             (optional: the large-margin term of DQfD, Hester et al. 2018, with a_E the corpus
              expert's action on the replayed state s; 0 in the paper's wording)
    acting = epsilon-greedy on q(s, .); epsilon falls linearly from eps_start to eps_end over
             the first eps_decay_episodes episodes (episode e: epsilon(e)), then stays at eps_end

The policy and target networks start from a checkpoint (the DAgger policy after episode
10, `dagger.py`) or from random weights (the cold-start ablation). A DAgger network's
outputs are cross-entropy logits (about +10 for the expert's action, -10 for others), not
returns (about -4 here): bootstrapping from them makes every non-terminal action look
better than succeeding (-1 + 0.9 * 10 > +2). So a checkpoint's output layer is first
rescaled, q0 = logit_scale * logits + value_offset, which keeps its greedy policy
(logit_scale > 0) and puts its outputs on the scale of returns (value_offset default: the
warm-start policy's mean return on the initial evaluation); logit_scale = 1 and
value_offset = 0 give the raw initialisation.

Transitions (s, a, r, s', done) go to a replay memory of preallocated torch ring buffers;
minibatches are index draws from a seeded torch generator. `done` is True only on success
(termination); a dialogue cut at M turns is a time limit, so its last transition bootstraps
from s' (its reward already holds the -2r penalty). The reward and preconditions are the
environment's (the paper's: -r per turn, +2r success, -2r at M turns, -Z for an illegal action).

Rollouts run on `BatchedFindTaskEnv`; an *episode* is one dialogue.
- Per-episode schedules (paper, cold): the policy changes only at an optimisation every C
  episodes, so the C episodes of a phase (or what remains of `episodes`) are played together
  in one batched environment without autoreset, each to its end. Episode e (0-based, counted
  over the whole run: e = the number of episodes of earlier phases plus its slot in the
  phase) explores with epsilon(e), i.e. with the rate the sequential loop gives an episode that
  starts after e finished ones. Its transitions enter the replay memory turn by turn, all
  slots of a turn together; then the phase's episode events run in order (optimisation at
  e % C == 0, target copy, metrics window, evaluation, checkpoint).
- Per-step schedule (alternative): `n_envs` = 100 dialogues stepped together with autoreset;
  episodes are counted in the order they end, and epsilon follows that count.
Each optimisation draws its K minibatches and their dropout masks at once (the masks generated
MASK_PIECE_STEPS steps at a time, as they are needed: the same draws), computes their TD
targets in one pass of the (frozen) target network over the distinct transitions drawn that
this target has not valued yet (the replay memory keeps each row's max_a' q_target(s', a') until
the next target copy or until the row is replaced: the same values, computed once; the corpus
expert's action on each state, for the margin term, was stored with the transition by the
rollout that visited it), then runs the K gradient steps (`td_updates`: the loss's gradient with respect to
q written out, the network's backward pass and Adam in `qnet.QNetTrainer`, numpy, no autograd); the
K losses are computed at once from the outputs the steps saw and stay tensors until a metrics
window reads them.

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
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from tqdm import tqdm

from corpus_tools.core.config import Inventory
from corpus_tools.core.spec import N_ACTIONS
from corpus_tools.core.tables import write_csv
from corpus_tools.dialogue.features import ObservationLayout
from corpus_tools.env.find_task import BatchedFindTaskEnv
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
    given (module docstring)."""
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
    """What a run produced: the trained network, metric windows, per-episode records, evaluations."""

    net: QNetwork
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
    rng = np.random.default_rng(cfg.seed)  # environment seeds and exploration
    gen = torch.Generator().manual_seed(cfg.seed)  # replay minibatches
    drop_rng = np.random.default_rng([cfg.seed, 1])  # dropout masks
    buf = ReplayBuffer(cfg.buffer_size, layout.size)
    eval_env = BatchedFindTaskEnv(cfg.eval_episodes, cfg.env, inv, user, autoreset=False)
    eval_seed = EVAL_SEED_OFFSET + 7919 * cfg.seed + 1

    initial_eval = evaluate_policy(QPolicy(net, masked=cfg.masked), eval_env, eval_seed).as_dict("eval_")
    evaluated: list[tuple[dict[str, Any], QNetwork]] = []  # (window row, its network), evaluated at the end
    offset = None
    if cfg.init == "checkpoint":
        offset = cfg.value_offset if cfg.value_offset is not None else initial_eval["eval_reward"]
        rescale_outputs(net, cfg.logit_scale, offset)
    target = copy.deepcopy(net).eval()
    trainer = QNetTrainer(net, cfg.lr, cfg.max_grad_norm)
    records = _Episodes()
    windows: list[dict[str, Any]] = []
    losses: list[torch.Tensor] = []  # of the current window, read when it is logged
    transitions = updates = 0

    def act(obs: np.ndarray, mask: np.ndarray, epsilon: float | np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Epsilon-greedy actions, whether the greedy action equals the expert's, the expert's actions."""
        greedy = net.greedy(obs, mask if cfg.masked else None)
        labels = expert.act(obs) if expert is not None else None
        agree = greedy == labels if labels is not None else np.zeros(len(obs), bool)
        return epsilon_greedy(greedy, mask, epsilon, cfg.masked, rng), agree, labels

    def store(obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, next_obs: np.ndarray,
              success: np.ndarray, labels: np.ndarray | None) -> None:
        nonlocal transitions
        buf.add(obs, actions, rewards, next_obs, success, masks_of(next_obs, codec), labels)
        transitions += len(obs)

    def copy_target() -> None:
        """target <- net; the buffer's kept next-state values were the old target's."""
        target.load_state_dict(net.state_dict())
        buf.forget_next_values()

    def update(k: int) -> None:
        """k gradient steps (none before learning_starts), their minibatches drawn at once."""
        nonlocal updates
        if buf.size >= max(cfg.learning_starts, cfg.batch_size):
            i = buf.draw(cfg.batch_size, gen, k)
            guide = gather(buf.data.expert_actions, i) if margin else None
            y = burst_targets(target, buf, i, cfg)
            losses.append(td_updates(trainer, gather(buf.data.obs, i), gather(buf.data.actions, i), y, cfg, drop_rng,
                                     guide))
            updates += k

    def reached(before: int, now: int) -> None:
        """The episode-count events of episodes before+1 .. now, in order: optimisation, target copy,
        metrics window (+ evaluation), checkpoint."""
        for ep in range(before + 1, now + 1):
            if cfg.train_every_episodes and ep % cfg.train_every_episodes == 0:
                update(cfg.gradient_steps)
            if cfg.target_sync_episodes and ep % cfg.target_sync_episodes == 0:
                copy_target()
            if ep % cfg.log_every == 0 or ep == cfg.episodes:
                lo = windows[-1]["episode"] if windows else 0
                loss = float(torch.cat(losses).mean()) if losses else None
                losses.clear()
                row = {"episode": ep, "transitions": transitions, "updates": updates,
                       "epsilon": float(cfg.epsilon(ep)), "loss": loss,
                       **records.window(lo, ep, expert is not None), "buffer": buf.size}
                row.update(dict.fromkeys(WINDOW_COLUMNS[-4:]))
                if ep == cfg.episodes or (cfg.eval_every and ep % cfg.eval_every == 0):
                    evaluated.append((row, copy.deepcopy(net).eval()))
                windows.append(row)
                bar.set_postfix(success=f"{row['success']:.2f}", reward=f"{row['reward']:.1f}")
            if checkpoint is not None and ((cfg.checkpoint_every and ep % cfg.checkpoint_every == 0)
                                           or ep == cfg.episodes):
                checkpoint(ep, net)
        bar.update(now - before)

    envs: dict[int, BatchedFindTaskEnv] = {}

    def phase(first: int, n: int) -> None:
        """Episodes first .. first + n - 1 played together to the end (the policy is fixed until
        the next optimisation); episode e explores with epsilon(e)."""
        if n not in envs:
            envs[n] = BatchedFindTaskEnv(n, cfg.env, inv, user, autoreset=False)
        env = envs[n]
        eps = cfg.epsilon(first + np.arange(n))
        obs, info = env.reset(seed=int(rng.integers(2**31)))
        ret, success = np.zeros(n), np.zeros(n, bool)
        turns, illegal, agree = (np.zeros(n, np.int64) for _ in range(3))
        while env.active.any():
            rows = np.flatnonzero(env.active)
            mask = info["action_mask"][rows].astype(bool)
            a, agreed, labels = act(obs[rows], mask, eps[rows])
            agree[rows] += agreed
            actions = np.zeros(n, np.int64)
            actions[rows] = a
            obs_rows = obs[rows]
            obs, rewards, term, _, info = env.step(actions)
            store(obs_rows, a, rewards[rows], obs[rows], term[rows], labels)
            ret += rewards
            success |= term
            turns[rows] += 1
            illegal[rows] += info["illegal"][rows]
        records.add(np.arange(n), reward=ret, success=success, turns=turns, illegal=illegal, agree=agree)

    def stepped() -> None:
        """The per-step schedule: n_envs dialogues with autoreset, one update per train_every_steps
        transitions, a target copy every target_sync_steps; episodes counted in the order they end."""
        n = cfg.n_envs
        env = BatchedFindTaskEnv(n, cfg.env, inv, user, autoreset=True)
        obs, info = env.reset(seed=int(rng.integers(2**31)))
        ret = np.zeros(n)
        turns, illegal, agree = (np.zeros(n, np.int64) for _ in range(3))
        credit = 0.0
        while len(records) < cfg.episodes:
            before = len(records)
            a, agreed, labels = act(obs, info["action_mask"].astype(bool), cfg.epsilon(before))
            next_obs, rewards, term, trunc, info = env.step(a)
            store(obs, a, rewards, info["final_obs"], term, labels)
            ret += rewards
            turns += 1
            illegal += info["illegal"]
            agree += agreed
            done = np.flatnonzero(term | trunc)
            records.add(done, reward=ret, success=term, turns=turns, illegal=illegal, agree=agree)
            for x in (ret, turns, illegal, agree):
                x[done] = 0
            obs = next_obs
            credit += n / cfg.train_every_steps
            if credit >= 1:
                update(int(credit))
                credit -= int(credit)
            if transitions // cfg.target_sync_steps > (transitions - n) // cfg.target_sync_steps:
                copy_target()
            reached(before, min(len(records), cfg.episodes))

    bar = tqdm(total=cfg.episodes, desc="dqn", unit="episode", disable=not progress)
    if cfg.train_every_episodes:
        while len(records) < cfg.episodes:
            before = len(records)
            phase(before, min(cfg.train_every_episodes, cfg.episodes - before))
            reached(before, len(records))
    else:
        stepped()
    bar.close()
    evals = evaluate_in_groups([QPolicy(s, masked=cfg.masked) for _, s in evaluated], cfg.eval_episodes, cfg.env,
                               inv, user, eval_seed)
    for (row, _), ev in zip(evaluated, evals, strict=True):
        row.update(ev.as_dict("eval_"))
    net.eval()
    return DQNResult(net, windows, records.arrays(cfg.episodes), initial_eval, offset, time.perf_counter() - start,
                     transitions, updates)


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
