"""Wall time of DQN, paper preset, on one core: ours vs stable-baselines3 on the same env steps.

    python benchmarks/bench_dqn.py [--episodes 6000] [--init CKPT_DIR] [--no-sb3] [--repeats 1]

1. ours: `dqn.train_dqn` with `DQNConfig.paper()` (6,000 dialogues; each optimisation phase's
   C = 500 dialogues played together in one batched env, then K = 500 updates; target copy
   every 2,000; the DQfD margin term towards the corpus expert, which SB3 has no counterpart
   of) from a DAgger checkpoint (--init, else a DAgger run of 10 episodes on the fixture
   corpus, timed separately; the expert is always fitted on the fixture corpus).
2. stable-baselines3's DQN on a single `FindTaskEnv` for the same number of env steps, set
   up like ours: the same network sizes and initial weights (rescaled DAgger outputs; SB3's
   network has no dropout), replay size, batch, learning rate, gamma, epsilon schedule,
   learning starts, train_freq = (500, "episode") with gradient_steps = 500, and the target
   copy every (env steps of our run) / 3 steps (our 2,000 episodes). SB3 is an optional
   extra: `pip install stable-baselines3 torch==2.13.0` (keep the torch pin).

Both run on one pinned core with one torch thread; torch's one-time lazy imports (the first
optimiser pulls in torch._dynamo, about 2 s) are paid before any timing. SB3 evaluates
nothing while it learns, so ours is timed twice: as the CLI runs it (greedy evaluation of
200 dialogues every 500 episodes) and without the periodic evaluation (like for like; the
ratio uses this one, best of --repeats, run before and after SB3 so that a change of the
machine's load between them shows). Wall and CPU seconds (the process's own) are both
printed; on a machine that other work shares, CPU seconds are the steadier figure. Prints a
table and the ratios (target: ours >= 20x faster).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

from pinning import pin_to_one_core

os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402

from corpus_tools.core.config import CorpusConfig  # noqa: E402
from corpus_tools.corpus.parse import parse_corpus  # noqa: E402
from corpus_tools.dialogue.replay import replay_corpus  # noqa: E402
from corpus_tools.env.find_task import FindTaskEnv  # noqa: E402
from corpus_tools.policy.dagger import DAggerConfig, train_dagger  # noqa: E402
from corpus_tools.policy.dqn import DQNConfig, DQNResult, rescale_outputs, train_dqn  # noqa: E402
from corpus_tools.policy.policies import CorpusExpert  # noqa: E402
from corpus_tools.policy.qnet import QNetwork  # noqa: E402

TARGET_RATIO = 20.0


def one_core() -> None:
    """Pin the process to one CPU so the figures are single-core ones; pay torch's lazy imports."""
    pin_to_one_core()
    torch.set_num_threads(1)
    torch.optim.Adam([torch.zeros(1, requires_grad=True)], fused=True)


def warm_start(init: Path | None) -> tuple[QNetwork, CorpusExpert, float]:
    """The DQN initial network, the corpus expert (margin term) and the seconds spent on DAgger
    (0 when the network is loaded)."""
    tables = parse_corpus(ROOT / "data" / "raw" / "fixture", CorpusConfig())
    expert = CorpusExpert.fit(replay_corpus(tables["moves"], tables["tasks"]))
    if init is not None:
        return QNetwork.load(init), expert, 0.0
    t0 = time.perf_counter()
    net = train_dagger(expert, dataclasses.replace(DAggerConfig(), episodes=10)).net
    return net, expert, time.perf_counter() - t0


def run_sb3(cfg: DQNConfig, init: QNetwork, value_offset: float, steps: int) -> tuple[float, float, int, int]:
    """stable-baselines3 DQN for `steps` env steps, set up like `cfg`; (wall s, CPU s, episodes, updates)."""
    from stable_baselines3 import DQN

    env = FindTaskEnv(cfg.env)
    model = DQN("MlpPolicy", env, learning_rate=cfg.lr, buffer_size=cfg.buffer_size,
                learning_starts=cfg.learning_starts, batch_size=cfg.batch_size, gamma=cfg.gamma,
                train_freq=(cfg.train_every_episodes, "episode"), gradient_steps=cfg.gradient_steps,
                target_update_interval=max(steps * cfg.target_sync_episodes // cfg.episodes, 1),
                exploration_fraction=cfg.eps_decay_episodes / cfg.episodes, exploration_initial_eps=cfg.eps_start,
                exploration_final_eps=cfg.eps_end, max_grad_norm=cfg.max_grad_norm,
                policy_kwargs={"net_arch": [init.cfg.hidden1, init.cfg.hidden2]}, seed=cfg.seed, device="cpu")
    net = QNetwork(init.cfg)
    net.load_state_dict(init.state_dict())
    rescale_outputs(net, cfg.logit_scale, value_offset)
    ours = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    for q in (model.q_net.q_net, model.q_net_target.q_net):
        for theirs, mine in zip([m for m in q if isinstance(m, torch.nn.Linear)], ours, strict=True):
            theirs.load_state_dict(mine.state_dict())
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=steps)
    return time.perf_counter() - t0, time.process_time() - c0, model._episode_num, model._n_updates


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=6000)
    parser.add_argument("--init", type=Path, help="DAgger checkpoint folder (default: a 10-episode DAgger here)")
    parser.add_argument("--no-sb3", action="store_true", help="time ours only")
    parser.add_argument("--repeats", type=int, default=1, help="runs of ours without evaluation (best counts)")
    args = parser.parse_args()
    one_core()
    init, expert, dagger_s = warm_start(args.init)
    cfg = dataclasses.replace(DQNConfig.paper(), episodes=args.episodes)

    def ours(config: DQNConfig) -> tuple[DQNResult, float]:
        """One run of ours and its CPU seconds."""
        c0 = time.process_time()
        result = train_dqn(config, init, expert=expert)
        return result, time.process_time() - c0

    with_eval, with_eval_cpu = ours(cfg)
    plain = dataclasses.replace(cfg, eval_every=0)
    runs = [ours(plain)]
    sb3 = None if args.no_sb3 else run_sb3(cfg, init, runs[0][0].value_offset, runs[0][0].transitions)
    runs += [ours(plain) for _ in range(args.repeats - 1)]
    best, best_cpu = min(r[0].wall_time_s for r in runs), min(r[1] for r in runs)
    first = runs[0][0]
    phases = f"phases of {cfg.train_every_episodes} batched"
    rows = [(f"ours, with evaluation ({phases})", cfg.episodes, with_eval.transitions, with_eval.updates,
             with_eval.wall_time_s, with_eval_cpu),
            (f"ours ({phases}), best of {len(runs)}", cfg.episodes, first.transitions, first.updates, best, best_cpu)]
    if sb3 is not None:
        sb3_s, sb3_cpu, sb3_episodes, updates = sb3
        rows.append(("stable-baselines3 (FindTaskEnv)", sb3_episodes, first.transitions, updates, sb3_s, sb3_cpu))
    if dagger_s:
        print(f"warm start: DAgger 10 episodes on the fixture corpus in {dagger_s:.1f} s (not counted below)")
    print(f"{'implementation':<44}{'episodes':>9}{'env steps':>11}{'updates':>9}{'wall s':>9}{'CPU s':>9}"
          f"{'steps/s':>10}")
    for name, episodes, steps, updates, seconds, cpu in rows:
        print(f"{name:<44}{episodes:>9}{steps:>11}{updates:>9}{seconds:>9.2f}{cpu:>9.2f}{steps / seconds:>10.0f}")
    print("ours without evaluation, every run (wall / CPU s; the first before SB3): "
          + ", ".join(f"{r.wall_time_s:.2f} / {c:.2f}" for r, c in runs))
    last = with_eval.windows[-1]
    print(f"ours: final greedy success {last['eval_success']:.3f}, turns {last['eval_turns']:.2f} "
          f"(initial {with_eval.initial_eval['eval_success']:.3f}, {with_eval.initial_eval['eval_turns']:.2f})")
    if sb3 is not None:
        for what, ratio in (("wall", sb3[0] / best), ("CPU", sb3[1] / best_cpu)):
            print(f"ratio sb3 / ours ({what}) = {ratio:.1f}x (target >= {TARGET_RATIO:.0f}x: "
                  f"{'met' if ratio >= TARGET_RATIO else 'MISSED'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
