"""DAgger warm-up of the HEL network (Ross et al. 2011, as in the seed).

One DAgger *episode* (the seed's term; an iteration of the algorithm) collects `rollouts`
dialogues with the error module on, records the expert's action on every visited observation,
aggregates them into D, retrains the network on D and saves checkpoint `ckpt_XX`, whose greedy
evaluations run together after the last episode. By default the agent always drives (beta0 = 0,
the seed's "expert actions recorded, not executed"). Details: docs/ARCHITECTURE.md, "DAgger".
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from corpus_tools.core.progress import progress_bar
from corpus_tools.core.config import Inventory
from corpus_tools.core.spec import N_ACTIONS
from corpus_tools.dialogue.features import ObservationLayout
from corpus_tools.env.find_task import BatchedFindTaskEnv
from corpus_tools.env.rollout import EpisodeTally, Observer, Step, rollout
from corpus_tools.policy.history import EVAL_SEED_OFFSET, ckpt_name, write_history
from corpus_tools.policy.policies import CorpusExpert, QPolicy, evaluate_in_groups
from corpus_tools.policy.qnet import (
    QNetConfig,
    QNetTrainer,
    QNetwork,
    step_numerics,
)
from corpus_tools.policy.settings import DAggerConfig
from corpus_tools.simulator.usermodel import UserPolicy

#: minibatches whose dropout masks are drawn together (`QNetwork.dropout_mask_chunks`): fewer calls, still in cache
MASK_PIECE_BATCHES = 8
HISTORY_COLUMNS = ("episode", "beta", "loss", "train_accuracy", "dataset_size", "expert_agreement",
                   "rollout_success", "rollout_turns", "rollout_reward", "eval_success", "eval_turns",
                   "eval_reward", "eval_illegal")






@dataclass
class DAggerResult:
    """The final network, the per-episode history and the aggregated dataset."""

    net: QNetwork
    history: list[dict[str, float]]
    obs: np.ndarray
    labels: np.ndarray




class _Collector(Observer):
    """One DAgger iteration's rollouts (`rollout` actor and observer): the executed action is the
    expert's with probability beta (one draw per slot and turn, every slot), else the agent's
    greedy one; the running slots' observations are kept with the expert's labels."""

    def __init__(self, net: QNetwork, expert: CorpusExpert, beta: float, rng: np.random.Generator, n: int) -> None:
        self.net, self.expert, self.beta, self.rng = net, expert, beta, rng
        self.tally = EpisodeTally(n)
        self.seen: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []
        self.agree = self.steps = 0

    def act(self, obs: np.ndarray, info: dict[str, Any], rows: np.ndarray) -> np.ndarray:
        self.expert_a, self.agent_a = self.expert.act(obs), self.net.greedy(obs)
        return np.where(self.rng.random(len(obs)) < self.beta, self.expert_a, self.agent_a)

    def on_step(self, step: Step) -> None:
        rows = step.rows
        self.seen.append(step.obs[rows])
        self.labels.append(self.expert_a[rows])
        self.agree += int((self.agent_a == self.expert_a)[rows].sum())
        self.steps += len(rows)
        self.tally.on_step(step)


def _collect(env: BatchedFindTaskEnv, net: QNetwork, expert: CorpusExpert, beta: float, seed: int,
             rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """One batch of rollouts: visited observations, the expert's labels, rollout statistics."""
    c = _Collector(net, expert, beta, rng, env.n)
    rollout(env, c.act, [c], seed=seed)
    stats = {"expert_agreement": c.agree / c.steps, "rollout_success": float(c.tally.success.mean()),
             "rollout_turns": float(c.tally.turns.mean()), "rollout_reward": float(c.tally.reward.mean())}
    return np.concatenate(c.seen), np.concatenate(c.labels), stats


def fit_classifier(trainer: QNetTrainer, obs: np.ndarray, labels: np.ndarray, cfg: DAggerConfig,
                   gen: torch.Generator, rng: np.random.Generator) -> tuple[float, float]:
    """`cfg.epochs` epochs of cross-entropy on (obs, labels), minibatches of `cfg.batch_size` in a
    fresh random order each epoch (dropout masks: an epoch's `dropout_masks` from `rng`, drawn
    MASK_PIECE_BATCHES minibatches at a time); (last epoch's mean loss, accuracy on D). The
    gradient of a minibatch's mean cross-entropy with respect to the logits q is
    (softmax(q) - onehot(y)) / B, written out in numpy for `QNetTrainer.step`; the epoch's loss is
    computed once, at its end, from the logits its steps saw."""
    x = np.ascontiguousarray(obs, np.float32)
    y = np.asarray(labels, np.int64)
    net = trainer.net.train()
    logits = np.empty((len(x), N_ACTIONS), np.float32)
    grad = np.empty_like(logits)
    with step_numerics():
        for _ in range(cfg.epochs):
            order = torch.randperm(len(x), generator=gen).numpy()
            xs, ys = x[order], y[order]
            onehot = np.zeros_like(logits)
            np.put_along_axis(onehot, ys[:, None], 1.0, 1)
            pieces = net.dropout_mask_chunks((len(x),), rng, MASK_PIECE_BATCHES * cfg.batch_size)
            batch_masks = ((m1[i:i + cfg.batch_size], m2[i:i + cfg.batch_size])
                           for m1, m2 in pieces for i in range(0, len(m1), cfg.batch_size))
            for start, masks in zip(range(0, len(x), cfg.batch_size), batch_masks, strict=True):
                b = slice(start, start + cfg.batch_size)
                q = trainer.forward(xs[b], masks, out=logits[b])
                p = grad[b]  # softmax(q) - onehot, over B; the row max by argmax: q.max(1) is slower on 9 columns
                np.subtract(q, np.take_along_axis(q, q.argmax(1)[:, None], 1), out=p)
                np.exp(p, out=p)
                p /= p.sum(1, keepdims=True)
                p -= onehot[b]
                p /= np.float32(len(q))
                trainer.step(p)
    loss = float(F.cross_entropy(torch.from_numpy(logits), torch.from_numpy(ys)))
    accuracy = float((net.greedy(obs) == labels).mean())
    return loss, accuracy


def train_dagger(expert: CorpusExpert, cfg: DAggerConfig, out: Path | None = None, user: UserPolicy | None = None,
                 inventory: Inventory | None = None, progress: bool = False) -> DAggerResult:
    """Run DAgger (one torch thread); with `out`, write `ckpt_XX` folders and metrics.json /
    metrics.csv into it. The checkpoints' greedy evaluations (step 4) run together after the
    last episode (`evaluate_in_groups`): the same dialogues and statistics as one evaluation per
    episode, with one environment step for all of them."""
    inv = inventory or Inventory()
    layout = ObservationLayout(inv)
    torch.set_num_threads(1)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)  # minibatch order
    drop_rng = np.random.default_rng([cfg.seed, 1])  # dropout masks
    net = QNetwork(QNetConfig(layout.size, N_ACTIONS, cfg.hidden1, cfg.hidden2, cfg.dropout))
    trainer = QNetTrainer(net, cfg.lr)
    env = BatchedFindTaskEnv(cfg.rollouts, cfg.env, inv, user, autoreset=False)
    data_obs = np.zeros((0, layout.size), np.float32)
    data_y = np.zeros(0, np.int64)
    history: list[dict[str, float]] = []
    snapshots: list[QNetwork] = []
    for episode in progress_bar(range(1, cfg.episodes + 1), desc="dagger", unit="episode", enabled=progress):
        beta = cfg.beta(episode)
        seen, labels, stats = _collect(env, net, expert, beta, int(rng.integers(2**31)), rng)
        data_obs = np.concatenate([data_obs, seen])
        data_y = np.concatenate([data_y, labels])
        loss, accuracy = fit_classifier(trainer, data_obs, data_y, cfg, gen, drop_rng)
        snapshots.append(copy.deepcopy(net).eval())  # its weights now; evaluated at the end
        history.append({"episode": episode, "beta": beta, "loss": loss, "train_accuracy": accuracy,
                        "dataset_size": len(data_y), **stats})
        if out is not None:
            net.save(out / ckpt_name(episode), extra={"policy": {"masked": False},
                                                       "dagger": {"episode": episode, "seed": cfg.seed}})
    evals = evaluate_in_groups([QPolicy(s) for s in snapshots], cfg.eval_rollouts, cfg.env, inv, user,
                               EVAL_SEED_OFFSET + cfg.seed)
    for row, ev in zip(history, evals, strict=True):
        row.update(ev.as_dict("eval_"))
    net.eval()
    if out is not None:
        write_history(history, out, {"algo": "dagger", "config": dataclasses.asdict(cfg)})
    return DAggerResult(net, history, data_obs, data_y)
