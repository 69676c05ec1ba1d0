"""DAgger warm-up and DQN: learning on the fixture corpus, schedules, checkpoints, the CLI stage."""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
import torch.nn.functional as F
import yaml

from corpus_tools.cli import main
from corpus_tools.core.config import CorpusConfig, section_from_dict
from corpus_tools.core.errors import InputError
from corpus_tools.corpus.parse import parse_corpus, write_tables
from corpus_tools.dialogue.features import OBSERVATION_LAYOUT
from corpus_tools.dialogue.replay import replay_corpus
from corpus_tools.env.find_task import BatchedFindTaskEnv, EnvConfig
from corpus_tools.policy.dagger import (
    HISTORY_COLUMNS,
    DAggerConfig,
    fit_classifier,
    train_dagger,
)
from corpus_tools.policy.dqn import (
    WINDOW_COLUMNS,
    Batch,
    DQNConfig,
    ReplayBuffer,
    burst_targets,
    epsilon_greedy,
    initial_network,
    masks_of,
    rescale_outputs,
    save_run,
    td_targets,
    td_updates,
    train_dqn,
)
from corpus_tools.policy.history import EVAL_SEED_OFFSET, ckpt_name
from corpus_tools.policy.policies import (
    CorpusExpert,
    ObsCodec,
    QPolicy,
    RandomPolicy,
    evaluate_policy,
)
from corpus_tools.policy.qnet import (
    QNetConfig,
    QNetTrainer,
    QNetwork,
    step_numerics,
)

FIXTURE_RAW = Path(__file__).resolve().parents[1] / "data" / "raw" / "fixture"
TINY_DAGGER = DAggerConfig(episodes=4, rollouts=32, epochs=4, batch_size=64, eval_rollouts=100, init_episode=3)
#: the paper's schedule scaled down: optimise every 100 episodes, target copy every 200
TINY_DQN = {"episodes": 300, "n_envs": 20, "train_every_episodes": 100, "gradient_steps": 40,
            "target_sync_episodes": 200, "learning_starts": 200, "log_every": 50, "eval_every": 100,
            "eval_episodes": 50, "checkpoint_every": 100}

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def tables() -> dict[str, pd.DataFrame]:
    return parse_corpus(FIXTURE_RAW, CorpusConfig())


@pytest.fixture(scope="module")
def expert(tables) -> CorpusExpert:
    return CorpusExpert.fit(replay_corpus(tables["moves"], tables["tasks"]))


@pytest.fixture(scope="module")
def dagger_run(expert, tmp_path_factory):
    out = tmp_path_factory.mktemp("dagger")
    return out, train_dagger(expert, TINY_DAGGER, out)


# --------------------------------------------------------------------------- DAgger

def test_dagger_policy_beats_random_on_the_fixture_corpus(dagger_run):
    _, result = dagger_run
    cfg = TINY_DAGGER
    env = BatchedFindTaskEnv(cfg.eval_rollouts, cfg.env, autoreset=False)
    seed = EVAL_SEED_OFFSET + cfg.seed
    learned = evaluate_policy(QPolicy(result.net), env, seed)
    rand = evaluate_policy(RandomPolicy(), env, seed)
    assert learned.success >= rand.success + 0.3
    assert learned.reward > rand.reward + 50 and learned.turns < rand.turns
    assert result.history[-1]["eval_success"] == pytest.approx(learned.success)


def test_dagger_history_checkpoints_and_metrics(dagger_run):
    out, result = dagger_run
    h = result.history
    assert [r["episode"] for r in h] == [1, 2, 3, 4] and all(r["beta"] == 0.0 for r in h)
    sizes = [r["dataset_size"] for r in h]
    assert sizes == sorted(sizes) and sizes[-1] == len(result.labels) == len(result.obs)
    assert h[-1]["expert_agreement"] > h[0]["expert_agreement"]  # the agent drives from episode 1 on
    assert h[-1]["rollout_success"] > h[0]["rollout_success"]
    assert all((out / ckpt_name(e) / "model.safetensors").is_file() for e in range(1, 5))
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["algo"] == "dagger" and len(saved["history"]) == 4
    assert saved["config"]["env"]["error_rate"] == 0.25 and saved["config"]["env"]["max_turns"] == 25
    csv = pd.read_csv(out / "metrics.csv")
    assert len(csv) == 4 and tuple(csv.columns) == HISTORY_COLUMNS


def test_dagger_history_evaluations_are_those_of_the_saved_checkpoints(dagger_run):
    """The evaluations run together after training: each row's eval_* figures are what its own
    checkpoint, loaded from disk, scores when evaluated alone on the evaluation dialogues."""
    out, result = dagger_run
    cfg = TINY_DAGGER
    env = BatchedFindTaskEnv(cfg.eval_rollouts, cfg.env, autoreset=False)
    for row in result.history:
        alone = evaluate_policy(QPolicy.load(out / ckpt_name(row["episode"])), env, EVAL_SEED_OFFSET + cfg.seed)
        assert {k: row[k] for k in alone.as_dict("eval_")} == alone.as_dict("eval_"), row["episode"]
    assert len({(r["eval_success"], r["eval_turns"]) for r in result.history}) > 1  # the checkpoints differ


def test_checkpoint_reloads_with_identical_greedy_actions(dagger_run):
    out, result = dagger_run
    env = BatchedFindTaskEnv(64, EnvConfig(error_rate=0.25), autoreset=False)
    obs, _ = env.reset(seed=3)
    obs = np.concatenate([obs, np.stack(result.obs[:500])])
    loaded = QNetwork.load(out / ckpt_name(4))
    assert np.array_equal(loaded.greedy(obs), result.net.greedy(obs))
    with torch.no_grad():
        assert torch.equal(loaded(torch.as_tensor(obs)), result.net(torch.as_tensor(obs)))


def test_dagger_is_deterministic_given_a_seed(expert):
    cfg = dataclasses.replace(TINY_DAGGER, episodes=2, rollouts=8, eval_rollouts=20)
    a, b = train_dagger(expert, cfg), train_dagger(expert, cfg)
    assert a.history == b.history and np.array_equal(a.labels, b.labels)
    c = train_dagger(expert, dataclasses.replace(cfg, seed=1))
    assert not np.array_equal(a.labels, c.labels)


def test_dagger_config_validation():
    assert DAggerConfig().episodes == 25 and DAggerConfig().init_episode == 10
    assert DAggerConfig().beta(1) == 0.0  # the paper: expert actions recorded, never executed
    assert DAggerConfig(beta0=1.0, beta_decay=0.5).beta(3) == 0.25
    with pytest.raises(ValueError):
        DAggerConfig(rollouts=0)
    with pytest.raises(InputError, match="unknown key"):
        section_from_dict(DAggerConfig, {"episodez": 3})
    assert section_from_dict(DAggerConfig, {"env": {"error_rate": 0.1, "reward": {"z": 10}}}).env.reward.z == 10


# --------------------------------------------------------------------------- DQN pieces

def test_replay_buffer_is_a_ring():
    buf = ReplayBuffer(5, 2)
    for start in (0, 3, 6):
        x = np.arange(start, start + 3, dtype=np.float32)
        buf.add(np.stack([x, x], 1), x.astype(np.int64), x, np.stack([x, x], 1), np.zeros(3), np.ones((3, 9), bool),
                x.astype(np.int64) % 9)
    assert buf.size == 5 and sorted(buf.data.actions.tolist()) == [4, 5, 6, 7, 8]  # the oldest were replaced
    i = buf.draw(64, torch.Generator().manual_seed(0), k=3)
    batch = buf.rows(i)
    assert batch.obs.shape == (3, 64, 2) and set(batch.actions.flatten().tolist()) <= {4, 5, 6, 7, 8}
    assert torch.equal(batch.rewards, batch.actions.float()) and torch.equal(batch.obs[..., 0], batch.rewards)
    assert torch.equal(batch.expert_actions, batch.actions % 9)
    assert torch.equal(buf.draw(64, torch.Generator().manual_seed(0), k=3), i)  # seeded index draws
    buf.add(np.zeros((1, 2)), np.zeros(1, np.int64), np.zeros(1), np.zeros((1, 2)), np.zeros(1), np.ones((1, 9), bool))
    assert buf.data.expert_actions[buf.pos - 1] == 0  # no expert: 0


def legal_somewhere(mask: np.ndarray) -> np.ndarray:
    """Random next-state masks with ask_object legal, as in every state of the task (a row with no
    legal action has no masked maximum: its target would be NaN in both computations)."""
    mask[:, 0] = True
    return mask


def test_burst_targets_equal_the_targets_of_every_draw():
    torch.manual_seed(0)
    buf = ReplayBuffer(300, OBSERVATION_LAYOUT.size)
    rng = np.random.default_rng(0)
    n, d = 250, OBSERVATION_LAYOUT.size
    buf.add(rng.random((n, d), dtype=np.float32), rng.integers(0, 9, n), rng.normal(size=n),
            rng.random((n, d), dtype=np.float32), rng.random(n) < 0.2, legal_somewhere(rng.random((n, 9)) < 0.6))
    target = QNetwork(QNetConfig(d, 9)).eval()
    gen = torch.Generator().manual_seed(1)
    i = buf.draw(32, gen, k=20)  # 640 draws of 250 rows
    for masked in (False, True):
        cfg = DQNConfig(masked=masked)
        buf.forget_next_values()  # another config: other values
        expected = td_targets(target, buf.rows(i), cfg)
        assert expected.shape == (20, 32) and torch.allclose(burst_targets(target, buf, i, cfg), expected, atol=1e-6)
    assert 0 < int(buf.valued.sum()) <= n
    for step in range(3):  # the next bursts reuse the values held, new rows and a new target are valued afresh
        if step == 1:
            buf.add(rng.random((80, d), dtype=np.float32), rng.integers(0, 9, 80), rng.normal(size=80),
                    rng.random((80, d), dtype=np.float32), rng.random(80) < 0.2, legal_somewhere(rng.random((80, 9)) < 0.6))
            assert not buf.valued[torch.arange(250, 300)].any() and not buf.valued[torch.arange(30)].any()  # the ring
        if step == 2:
            rescale_outputs(target, 2.0, 1.0)
            buf.forget_next_values()
        i = buf.draw(32, gen, k=20)
        got = burst_targets(target, buf, i, cfg)
        assert torch.allclose(got, td_targets(target, buf.rows(i), cfg), atol=1e-6)


def test_td_updates_move_q_to_the_bellman_target():
    torch.manual_seed(0)
    cfg = DQNConfig(gamma=0.5, lr=1e-2, max_grad_norm=0.0)
    net = QNetwork(QNetConfig(2, 9, 16, 16, 0.0))
    target = QNetwork(QNetConfig(2, 9, 16, 16, 0.0))
    with torch.no_grad():
        for p in target.parameters():
            p.zero_()
        target.net[-1].bias.fill_(4.0)  # max_a' q_target(s', a') = 4
    trainer = QNetTrainer(net, cfg.lr)
    s = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    one = (s, torch.tensor([3, 5]), torch.tensor([-1.0, 2.0]), s, torch.tensor([0.0, 1.0]),
           torch.ones(2, 9, dtype=torch.bool), torch.zeros(2, dtype=torch.int64))
    batches = Batch(*(x.expand(300, *x.shape) for x in one))  # 300 steps on the same minibatch
    y = td_targets(target.eval(), batches, cfg)
    losses = td_updates(trainer, batches.obs, batches.actions, y, cfg, np.random.default_rng(0))
    q = net(s).detach()
    assert losses.shape == (300,) and losses[-1] < 1e-3 < losses[0]
    assert q[0, 3].item() == pytest.approx(-1 + 0.5 * 4, abs=0.05)  # bootstraps
    assert q[1, 5].item() == pytest.approx(2.0, abs=0.05)  # terminal: no bootstrap


def random_burst(k: int, b: int, obs_dim: int, seed: int) -> Batch:
    """k minibatches of b random transitions with random expert labels."""
    g = torch.Generator().manual_seed(seed)
    return Batch(torch.rand(k, b, obs_dim, generator=g), torch.randint(0, 9, (k, b), generator=g),
                 torch.randn(k, b, generator=g), torch.rand(k, b, obs_dim, generator=g),
                 (torch.rand(k, b, generator=g) < 0.2).float(), torch.rand(k, b, 9, generator=g) < 0.7,
                 torch.randint(0, 9, (k, b), generator=g))


def test_trainer_backward_equals_autograd():
    torch.manual_seed(0)
    net = QNetwork(QNetConfig(OBSERVATION_LAYOUT.size, 9, 32, 16, 0.25))
    reference = copy.deepcopy(net)
    x = torch.randn(40, OBSERVATION_LAYOUT.size)
    masks = net.dropout_masks((40,), np.random.default_rng(0))
    dq = torch.randn(40, 9)
    (reference(x, masks) * dq).sum().backward()  # d/dq of sum(q * dq) = dq
    trainer = QNetTrainer(net, 1e-3)
    q = trainer.forward(x.numpy(), masks)
    trainer.backward(dq.numpy())
    with torch.no_grad():
        assert np.allclose(q, reference(x, masks).numpy(), rtol=0, atol=1e-6)
    for g, p in zip(trainer.grads, reference.parameters(), strict=True):  # equal up to float32 rounding
        assert g.shape == p.shape and np.allclose(g, p.grad.numpy(), rtol=1e-5, atol=1e-6)
    assert np.abs(trainer.grad).sum() > 0 and (masks[0] == 0).any()


def test_trainer_steps_equal_autograd_and_torch_adam_step_by_step():
    """500 steps, each from the trainer's weights: the written-out gradient equals autograd's to 1e-6
    of its largest entry, and the folded Adam update equals torch.optim.Adam's (fed the same
    gradients) to 1e-7. Free-running, the two drift apart after a few hundred steps instead
    (numpy's sgemm rounds differently from torch's until some unit's pre-activation changes sign
    in one of them: `test_td_updates_equal_the_autograd_loop`)."""
    torch.manual_seed(0)
    net = QNetwork(QNetConfig(OBSERVATION_LAYOUT.size, 9))
    reference = copy.deepcopy(net)
    trainer = QNetTrainer(net, 1e-3)
    opt = torch.optim.Adam(reference.parameters(), lr=1e-3, foreach=False)
    g = torch.Generator().manual_seed(3)
    x, targets = torch.rand(500, 64, OBSERVATION_LAYOUT.size, generator=g), torch.randn(500, 64, 9, generator=g)
    masks = net.dropout_masks((500, 64), np.random.default_rng(4))
    worst_grad = worst_step = 0.0
    with step_numerics():
        for j in range(500):
            with torch.no_grad():
                for mine, p in zip(net.parameters(), reference.parameters(), strict=True):
                    p.copy_(mine)
            before = trainer.theta.copy()
            q = trainer.forward(x[j].numpy(), (masks[0][j], masks[1][j]))
            dq = (2.0 / q.size) * (q - targets[j].numpy())
            opt.zero_grad()
            F.mse_loss(reference(x[j], (masks[0][j], masks[1][j])), targets[j]).backward()
            trainer.step(dq)
            expected = torch.cat([p.grad.reshape(-1) for p in reference.parameters()]).numpy()
            mine = np.concatenate([gr.reshape(-1) for gr in trainer.grads])
            worst_grad = max(worst_grad, float(np.abs(mine - expected).max() / np.abs(expected).max()))
            for gr, p in zip(trainer.grads, reference.parameters(), strict=True):
                p.grad.copy_(torch.from_numpy(gr))  # Adam on the same gradients
            opt.step()
            adam = torch.cat([p.detach().reshape(-1) for p in reference.parameters()]).numpy()
            ours = torch.cat([p.detach().reshape(-1) for p in net.parameters()]).numpy()
            worst_step = max(worst_step, float(np.abs(ours - adam).max()))
    assert worst_grad < 1e-6 and worst_step < 1e-7
    assert np.abs(trainer.theta - before).max() > 1e-4  # the last step still moved the weights


def autograd_td_updates(net: QNetwork, target: QNetwork, opt: torch.optim.Optimizer, batches: Batch, cfg: DQNConfig,
                        rng: np.random.Generator, expert_actions: torch.Tensor | None) -> torch.Tensor:
    """The reference for `td_updates`: the loss of each minibatch built with autograd, stepped with
    torch.optim (the loop `td_updates` replaced)."""
    y = td_targets(target, batches, cfg)
    drop1, drop2 = net.dropout_masks(tuple(y.shape), rng)
    losses = torch.empty(len(y))
    for j in range(len(y)):
        q_all = net(batches.obs[j], (drop1[j], drop2[j]))
        q = q_all.gather(1, batches.actions[j][:, None]).squeeze(1)
        loss = F.mse_loss(q, y[j]) if cfg.loss == "mse" else F.smooth_l1_loss(q, y[j])
        if expert_actions is not None:
            a_e = expert_actions[j][:, None]
            margins = torch.full_like(q_all, cfg.margin).scatter_(1, a_e, 0.0)
            loss = loss + cfg.margin_weight * ((q_all + margins).max(1).values - q_all.gather(1, a_e).squeeze(1)).mean()
        opt.zero_grad()
        loss.backward()
        if cfg.max_grad_norm:
            torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.max_grad_norm)
        opt.step()
        losses[j] = loss.detach()
    return losses


@pytest.mark.parametrize("loss, max_grad_norm, margin_weight, masked",
                         [("mse", 0.0, 1.0, False), ("huber", 0.5, 0.0, True), ("mse", 0.0, 0.0, False)])
def test_td_updates_equal_the_autograd_loop(loss, max_grad_norm, margin_weight, masked):
    """The written-out gradient steps give the autograd loop's losses and weights (torch.optim.Adam) over
    40 steps, to 1e-6. Not over many more: numpy's sgemm rounds differently from torch's, and once a
    hidden unit's pre-activation near 0 takes the other sign in one run the two trajectories part
    (measured on bursts of 500 with the 35-wide observation: after 255 and 340 steps in the
    squared-error cases, never in the Huber one; the losses then stay within 0.4 % and the weights
    within 0.04 of each other; with the 43-wide one the margin case's weights are 2.2e-6 apart at 60)."""
    cfg = DQNConfig(loss=loss, max_grad_norm=max_grad_norm, margin_weight=margin_weight, masked=masked, lr=1e-3)
    torch.manual_seed(0)
    net = QNetwork(QNetConfig(OBSERVATION_LAYOUT.size, 9))
    target = copy.deepcopy(net).eval()
    reference = copy.deepcopy(net)
    rescale_outputs(target, 0.5, -1.0)
    batches = random_burst(40, 64, OBSERVATION_LAYOUT.size, seed=1)
    guide = batches.expert_actions if margin_weight else None
    opt = torch.optim.Adam(reference.parameters(), lr=cfg.lr, foreach=False)
    expected = autograd_td_updates(reference, target, opt, batches, cfg, np.random.default_rng(5), guide)
    y = td_targets(target, batches, cfg)
    losses = td_updates(QNetTrainer(net, cfg.lr, cfg.max_grad_norm), batches.obs, batches.actions, y, cfg,
                        np.random.default_rng(5), guide)
    assert losses.shape == (40,) and torch.allclose(losses, expected, atol=1e-6)
    assert not torch.allclose(losses[-1], losses[0])  # the steps moved the network
    for name, p in reference.state_dict().items():
        assert torch.allclose(net.state_dict()[name], p, atol=1e-6), name
    fused = copy.deepcopy(net)  # the fused Adam of the former loop: the same up to rounding
    fused_losses = autograd_td_updates(fused, target, torch.optim.Adam(fused.parameters(), lr=cfg.lr, fused=True),
                                       batches, cfg, np.random.default_rng(6), guide)
    again = td_updates(QNetTrainer(copy.deepcopy(net), cfg.lr, cfg.max_grad_norm), batches.obs, batches.actions, y,
                       cfg, np.random.default_rng(6), guide)
    assert torch.allclose(again[:5], fused_losses[:5], atol=1e-5)


def test_fit_classifier_equals_the_autograd_loop():
    torch.manual_seed(0)
    net = QNetwork(QNetConfig(OBSERVATION_LAYOUT.size, 9))
    reference = copy.deepcopy(net)
    rng = np.random.default_rng(0)
    obs = rng.random((300, OBSERVATION_LAYOUT.size), dtype=np.float32)
    labels = obs[:, :9].argmax(1)  # learnable labels
    cfg = DAggerConfig(epochs=8, batch_size=64)
    loss, accuracy = fit_classifier(QNetTrainer(net, cfg.lr), obs, labels, cfg, torch.Generator().manual_seed(1),
                                    np.random.default_rng(2))
    opt = torch.optim.Adam(reference.parameters(), lr=cfg.lr, foreach=False)
    gen, drop_rng = torch.Generator().manual_seed(1), np.random.default_rng(2)
    x, y = torch.as_tensor(obs), torch.as_tensor(labels)
    for _ in range(cfg.epochs):  # the autograd loop fit_classifier replaced
        order = torch.randperm(len(x), generator=gen)
        drop1, drop2 = reference.dropout_masks((len(x),), drop_rng)
        total = 0.0
        for start in range(0, len(x), cfg.batch_size):
            b, rows = order[start:start + cfg.batch_size], slice(start, start + cfg.batch_size)
            step_loss = F.cross_entropy(reference(x[b], (drop1[rows], drop2[rows])), y[b])
            opt.zero_grad()
            step_loss.backward()
            opt.step()
            total += float(step_loss.detach()) * len(b)
    assert loss == pytest.approx(total / len(x), abs=1e-6) and loss < np.log(9)
    for name, p in reference.state_dict().items():  # 40 Adam steps apart from rounding (lr 1e-3 a step)
        assert torch.allclose(net.state_dict()[name], p, atol=1e-5), name
    logits = torch.randn(64, 9, requires_grad=True)  # the gradient fit_classifier writes out
    F.cross_entropy(logits, y[:64]).backward()
    written = torch.softmax(logits.detach(), 1).sub_(F.one_hot(y[:64], 9).float()).div_(64)
    assert torch.allclose(written, logits.grad, atol=1e-7)
    assert accuracy == float((reference.greedy(obs) == labels).mean()) > 1 / 9 + 0.05


def test_trainer_clips_like_clip_grad_norm_and_saves_its_weights(tmp_path):
    torch.manual_seed(0)
    net = QNetwork(QNetConfig(OBSERVATION_LAYOUT.size, 9, 16, 8, 0.0))
    reference = copy.deepcopy(net)
    x, dq = torch.randn(32, OBSERVATION_LAYOUT.size), 100 * torch.randn(32, 9)
    masks = net.dropout_masks((32,), np.random.default_rng(0))
    (reference(x, masks) * dq).sum().backward()
    total = torch.nn.utils.clip_grad_norm_(reference.parameters(), 0.1)
    torch.optim.SGD(reference.parameters(), lr=1.0).step()  # one Adam step of lr is sign-like: compare g directly
    trainer = QNetTrainer(net, 1e-2, max_grad_norm=0.1)
    trainer.forward(x.numpy(), masks)
    with step_numerics():
        trainer.step(dq.numpy())
    assert total > 1 and np.linalg.norm(trainer.grad) == pytest.approx(0.1, rel=1e-4)
    assert np.allclose(trainer.grad, torch.cat([p.grad.reshape(-1) for p in reference.parameters()]).numpy(), atol=1e-6)
    net.save(tmp_path / "net")  # the parameters are views of one vector: saved and reloaded all the same
    loaded = QNetwork.load(tmp_path / "net")
    assert all(torch.equal(v, net.state_dict()[k]) for k, v in loaded.state_dict().items())
    assert not torch.equal(loaded.net[0].weight, reference.net[0].weight)  # the step changed the weights


def test_step_numerics_flush_subnormals_on_one_blas_thread_inside_the_block_only():
    from threadpoolctl import threadpool_info

    tiny = torch.tensor([1e-39])  # subnormal in float32
    with step_numerics():
        assert (tiny * 1.0).item() == 0.0 and (tiny.numpy() * np.float32(1.0))[0] == 0.0  # numpy too
        assert {d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"} == {1}
    assert (tiny * 1.0).item() > 0.0 and (tiny.numpy() * np.float32(1.0))[0] > 0.0


def test_dropout_masks_are_the_training_mode_dropout():
    torch.manual_seed(0)
    net = QNetwork(QNetConfig(OBSERVATION_LAYOUT.size, 9, 32, 16, 0.25))
    m1, m2 = net.dropout_masks((200, 8), np.random.default_rng(0))
    assert m1.shape == (200, 8, 32) and m2.shape == (200, 8, 16)
    assert np.unique(m1).tolist() == pytest.approx([0.0, 1 / 0.75]) and abs((m1 == 0).mean() - 0.25) < 0.01
    assert abs((m2 == 0).mean() - 0.25) < 0.01 and m1.dtype == m2.dtype == np.float32
    odd = QNetwork(QNetConfig(OBSERVATION_LAYOUT.size, 9, 3, 5, 0.0)).dropout_masks((7,), np.random.default_rng(1))
    assert [m.shape for m in odd] == [(7, 3), (7, 5)] and all(bool((m == 1).all()) for m in odd)  # p = 0: all kept
    for p, shape in ((0.1, (50, 3)), (0.25, (8,)), (0.5, (4, 5))):  # numpy's float32 draws' masks, bit for bit
        small = QNetwork(QNetConfig(OBSERVATION_LAYOUT.size, 9, 6, 5, p))
        rng, ref = np.random.default_rng(3), np.random.default_rng(3)
        for _ in range(2):
            got = small.dropout_masks(shape, rng)
            for m, h in zip(got, (6, 5), strict=True):
                expected = (ref.random((*shape, h), dtype=np.float32) < 1.0 - p) * np.float32(1 / (1 - p))
                assert np.array_equal(m, expected)
    for hidden, p, shape, rows in (((128, 64), 0.1, (50, 128), 16), ((6, 5), 0.25, (7, 3), 2), ((6, 5), 0.25, (7, 4), 3),
                                   ((3, 5), 0.0, (5,), 2), ((128, 64), 0.1, (1000,), 128), ((6, 5), 0.5, (9,), 3)):
        small = QNetwork(QNetConfig(OBSERVATION_LAYOUT.size, 9, *hidden, p))  # in pieces: the same masks, the same rng
        rng, ref = np.random.default_rng(7), np.random.default_rng(7)
        rng.random(3, dtype=np.float32), ref.random(3, dtype=np.float32)  # a buffered 32-bit half to keep
        whole = small.dropout_masks(shape, ref)
        pieces = [(a.copy(), b.copy()) for a, b in small.dropout_mask_chunks(shape, rng, rows)]
        assert len(pieces) == -(-shape[0] // rows) and all(len(a) <= rows for a, _ in pieces)
        for layer in range(2):
            assert np.array_equal(np.concatenate([piece[layer] for piece in pieces]), whole[layer])
        assert np.array_equal(rng.random(5, dtype=np.float32), ref.random(5, dtype=np.float32))
        assert rng.integers(2**62) == ref.integers(2**62)
    x = torch.rand(8, OBSERVATION_LAYOUT.size)
    with torch.no_grad():
        ones = (torch.ones(8, 32), torch.ones(8, 16))
        assert torch.allclose(net(x, ones), net.eval()(x))  # all kept, unscaled: the evaluation network
        masked = net(x, (m1[0], m2[0]))
        fc1, _, _, fc2, _, _, out = net.net
        manual = out(torch.relu(fc2(torch.relu(fc1(x)) * torch.from_numpy(m1[0]))) * torch.from_numpy(m2[0]))
    assert torch.equal(masked, manual)


def test_rescale_keeps_greedy_actions():
    torch.manual_seed(1)
    net = QNetwork(QNetConfig(OBSERVATION_LAYOUT.size, 9))
    x = np.random.default_rng(0).random((50, OBSERVATION_LAYOUT.size)).astype(np.float32)
    before = net.greedy(x)
    with torch.no_grad():
        q0 = net.eval()(torch.as_tensor(x))
    rescale_outputs(net, 0.1, -3.0)
    with torch.no_grad():
        assert torch.allclose(net(torch.as_tensor(x)), 0.1 * q0 - 3.0, atol=1e-5)
    assert np.array_equal(net.greedy(x), before)


def test_dqn_presets_and_epsilon_schedule():
    p, alt, cold = DQNConfig.paper(), DQNConfig.alternative(), DQNConfig.cold()
    assert (p.train_every_episodes, p.target_sync_episodes, p.episodes, p.init) == (500, 2000, 6000, "checkpoint")
    assert not p.masked and p.env.reward.max_turns == 20 and p.env.reward.z == 50
    assert (alt.train_every_steps, alt.target_sync_steps, alt.loss, alt.masked) == (4, 1000, "huber", True)
    assert (cold.init, cold.episodes) == ("random", 10_000)
    assert dataclasses.replace(cold, init="checkpoint", episodes=6000, margin_weight=1.0) == p
    assert p.margin_weight == 1.0 and cold.margin_weight == alt.margin_weight == 0.0
    assert p.epsilon(0) == p.eps_start and p.epsilon(p.eps_decay_episodes) == p.eps_end == p.epsilon(10**6)
    assert p.epsilon(p.eps_decay_episodes // 2) == pytest.approx((p.eps_start + p.eps_end) / 2)
    episodes = np.arange(0, 2 * p.eps_decay_episodes, 37)
    assert np.array_equal(p.epsilon(episodes), [p.epsilon(int(e)) for e in episodes])  # per-episode, vectorised
    with pytest.raises(ValueError, match="exactly one"):
        dataclasses.replace(p, train_every_steps=4)
    with pytest.raises(ValueError):
        DQNConfig.preset("fast")
    with pytest.raises(InputError, match="unknown key"):
        section_from_dict(DQNConfig, {"gama": 0.9})


def test_dqn_improves_reward_over_its_random_init():
    """...and outputs the evaluated network with the best greedy return (`keep="best"`, the alternative
    preset's): the checkpoint of that window, not necessarily the last network."""
    cfg = dataclasses.replace(DQNConfig.alternative(), init="random", episodes=300, n_envs=20, env=EnvConfig(),
                              learning_starts=200, target_sync_steps=200, eps_start=0.5, eps_decay_episodes=200,
                              masked=False, log_every=50, eval_every=100, eval_episodes=100, checkpoint_every=100)
    assert cfg.keep == "best"
    saved: dict[int, dict] = {}
    result = train_dqn(cfg, checkpoint=lambda ep, net: saved.setdefault(ep, copy.deepcopy(net.state_dict())))
    final = result.windows[-1]
    assert result.initial_eval["eval_success"] == 0.0
    assert final["eval_reward"] > result.initial_eval["eval_reward"] + 10 and final["eval_success"] >= 0.5
    assert len(result.episodes["reward"]) == 300 and [w["episode"] for w in result.windows][-1] == 300
    evaluated = {w["episode"]: w["eval_reward"] for w in result.windows if w["eval_reward"] is not None}
    assert sorted(evaluated) == [100, 200, 300] == sorted(saved)
    best = max(evaluated.values())
    assert result.kept_episode == max(ep for ep, r in evaluated.items() if r == best)
    kept = result.net.state_dict()
    assert all(torch.equal(kept[k], v) for k, v in saved[result.kept_episode].items())


def test_dqn_is_deterministic_and_checkpoints(dagger_run, expert, tmp_path):
    out, _ = dagger_run
    init = QNetwork.load(out / ckpt_name(3))
    cfg = dataclasses.replace(DQNConfig.paper(), **{**TINY_DQN, "episodes": 200})
    saved: dict[int, dict] = {}
    a = train_dqn(cfg, init, expert=expert,
                  checkpoint=lambda ep, net: saved.setdefault(ep, copy.deepcopy(net.state_dict())))
    b = train_dqn(cfg, init, expert=expert)
    assert a.windows == b.windows and np.array_equal(a.episodes["reward"], b.episodes["reward"])
    assert cfg.keep == "last" and a.kept_episode == 200  # the paper preset outputs its last network
    for run, folder in ((a, tmp_path / "a"), (b, tmp_path / "b")):
        save_run(run, cfg, folder)
        run.net.save(folder / "final")
    for name in ("metrics.csv", "episodes.csv", "final/model.safetensors"):  # byte-identical reruns
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    assert sorted(saved) == [100, 200] and a.updates == 2 * cfg.gradient_steps
    assert all(torch.equal(saved[200][k], v) for k, v in a.net.state_dict().items())
    assert a.value_offset == pytest.approx(a.initial_eval["eval_reward"])


def test_margin_term_keeps_the_warm_start(dagger_run, expert):
    """The literal warm start collapses after its first optimisation phase; the DQfD margin keeps it."""
    _, dagger = dagger_run
    cfg = dataclasses.replace(DQNConfig.paper(), **{**TINY_DQN, "episodes": 400, "eval_episodes": 200})
    kept = train_dqn(cfg, dagger.net, expert=expert)
    lost = train_dqn(dataclasses.replace(cfg, margin_weight=0.0), dagger.net)

    def after_training(result):
        return [w["eval_success"] for w in result.windows if w["eval_success"] is not None and w["updates"]]

    assert np.mean(after_training(kept)) > np.mean(after_training(lost)) + 0.4
    assert after_training(kept)[-1] >= kept.initial_eval["eval_success"] - 0.1
    with pytest.raises(ValueError, match="expert"):
        train_dqn(cfg, dagger.net)


def sequential_dqn(cfg: DQNConfig, init: QNetwork, expert: CorpusExpert) -> tuple[np.ndarray, float]:
    """The reference for the batched phase rollouts: the paper schedule played one dialogue at a
    time (episode e explores with epsilon(e), e = the dialogues finished before it), with the
    module's update. Returns the training episodes' successes and the final greedy success (own
    seeds: comparable in distribution only)."""
    layout, codec = OBSERVATION_LAYOUT, ObsCodec(OBSERVATION_LAYOUT)
    net = initial_network(cfg, layout.size, init)
    eval_env = BatchedFindTaskEnv(cfg.eval_episodes, cfg.env, autoreset=False)
    eval_seed = EVAL_SEED_OFFSET + 7919 * cfg.seed + 1
    rescale_outputs(net, cfg.logit_scale, evaluate_policy(QPolicy(net), eval_env, eval_seed).reward)
    target = copy.deepcopy(net).eval()
    trainer = QNetTrainer(net, cfg.lr, cfg.max_grad_norm)
    rng, gen = np.random.default_rng(cfg.seed + 1000), torch.Generator().manual_seed(cfg.seed + 1000)
    drop_rng = np.random.default_rng(cfg.seed + 2000)
    buf = ReplayBuffer(cfg.buffer_size, layout.size)
    env = BatchedFindTaskEnv(1, cfg.env, autoreset=False)
    success = np.zeros(cfg.episodes, bool)
    for episode in range(1, cfg.episodes + 1):
        obs, info = env.reset(seed=int(rng.integers(2**31)))
        while env.active[0]:
            actions = epsilon_greedy(net.greedy(obs), info["action_mask"].astype(bool), cfg.epsilon(episode - 1),
                                     False, rng)
            next_obs, rewards, term, _, info = env.step(actions)
            buf.add(obs, actions, rewards, next_obs, term, masks_of(next_obs, codec), expert.act(obs))
            success[episode - 1] |= term[0]
            obs = next_obs
        if episode % cfg.train_every_episodes == 0 and buf.size >= cfg.learning_starts:
            batches = buf.rows(buf.draw(cfg.batch_size, gen, cfg.gradient_steps))
            td_updates(trainer, batches.obs, batches.actions, td_targets(target, batches, cfg), cfg, drop_rng,
                       batches.expert_actions)
        if episode % cfg.target_sync_episodes == 0:
            target.load_state_dict(net.state_dict())
    return success, evaluate_policy(QPolicy(net), eval_env, eval_seed).success


@pytest.mark.slow
def test_batched_phases_learn_like_the_sequential_loop(dagger_run, expert):
    """Each optimisation phase's episodes played together behave like the sequential loop: the same
    success before the first optimisation (same policy, same epsilon per episode) and comparable
    final greedy success (on the tiny schedule the warm start collapses in some seeds of either loop,
    as it did in some seeds of the autoreset loop this replaced)."""
    _, dagger = dagger_run
    cfg = dataclasses.replace(DQNConfig.paper(), **{**TINY_DQN, "eval_episodes": 200})
    phase = cfg.train_every_episodes
    first = {"batched": [], "sequential": []}
    final = {"batched": [], "sequential": []}
    for seed in range(4):
        run = train_dqn(dataclasses.replace(cfg, seed=seed), dagger.net, expert=expert)
        assert run.updates == 3 * cfg.gradient_steps and len(run.episodes["reward"]) == cfg.episodes
        first["batched"].append(run.episodes["success"][:phase].mean())
        final["batched"].append(run.windows[-1]["eval_success"])
        success, greedy = sequential_dqn(dataclasses.replace(cfg, seed=seed), dagger.net, expert)
        first["sequential"].append(success[:phase].mean())
        final["sequential"].append(greedy)
    print("first phase training success", first, "final greedy success", final)
    assert abs(np.mean(first["batched"]) - np.mean(first["sequential"])) <= 0.05
    assert abs(np.mean(final["batched"]) - np.mean(final["sequential"])) <= 0.25
    assert np.mean(final["batched"]) >= 0.5 and np.mean(final["sequential"]) >= 0.5


# --------------------------------------------------------------------------- CLI

def _write_tables(tables, folder: Path) -> Path:
    write_tables(tables, folder)
    return folder


def test_cli_dagger_then_dqn_writes_everything(tables, tmp_path):
    tab = _write_tables(tables, tmp_path / "tables")
    config = tmp_path / "train.yaml"
    config.write_text(yaml.safe_dump({"dagger": {**dataclasses.asdict(TINY_DAGGER), "env": {"error_rate": 0.25}},
                                      "dqn": TINY_DQN}))
    dag = tmp_path / "dagger"
    assert main(["train-policy", "--algo", "dagger", "--tables", str(tab), "--out", str(dag),
                 "--config", str(config)]) == 0
    assert {"expert.json", "metrics.json", "metrics.csv", "loss.png", "success_turns.png", "ckpt_04"} <= {
        p.name for p in dag.iterdir()}
    dqn = tmp_path / "dqn"
    assert main(["train-policy", "--algo", "dqn", "--tables", str(tab), "--init", str(dag), "--out", str(dqn),
                 "--config", str(config), "--seed", "3"]) == 0
    names = {p.name for p in dqn.iterdir()}
    assert {"metrics.json", "metrics.csv", "episodes.csv", "loss_reward.png", "success_turns.png", "final",
            "ckpt_00100", "ckpt_00300"} <= names
    metrics = json.loads((dqn / "metrics.json").read_text())
    assert metrics["config"]["seed"] == 3 and metrics["preset"] == "paper" and metrics["init"].endswith("dagger")
    windows = pd.read_csv(dqn / "metrics.csv")
    assert tuple(windows.columns) == WINDOW_COLUMNS and len(windows) == 6 and windows["expert_agreement"].between(0, 1).all()
    assert len(pd.read_csv(dqn / "episodes.csv")) == 300
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp folders left


def test_cli_bad_input_exits_2_without_output(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["train-policy", "--algo", "dagger", "--tables", str(tmp_path / "nope"), "--out", str(out)]) == 2
    assert "tables folder not found" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["train-policy", "--algo", "dagger", "--tables", str(tmp_path / "empty"), "--out", str(out)]) == 2
    assert "moves" in capsys.readouterr().err
    assert main(["train-policy", "--algo", "dqn", "--out", str(out)]) == 2  # paper preset needs --init
    assert main(["train-policy", "--algo", "dqn", "--preset", "cold", "--init", str(tmp_path), "--out", str(out)]) == 2
    assert main(["train-policy", "--algo", "dqn", "--init", str(tmp_path / "empty"), "--out", str(out)]) == 2
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
