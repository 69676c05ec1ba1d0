"""Steps per second of FindTaskEnv and BatchedFindTaskEnv (RuleUser), on one core.

    OMP_NUM_THREADS=1 python benchmarks/bench_env.py [--steps N] [--batch 1024] [--repeat 3]

Actions are random legal ones (drawn from info["action_mask"]); episodes reset
as they end. Two settings: clean (no noise, no error injection) and the paper's
noisy one (error injection 0.25, user-study perception noise). Targets: single
env >= 5,000 steps/s, batched (n = 1024) >= 100,000 steps/s.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from corpus_tools.env.find_task import BatchedFindTaskEnv, EnvConfig, FindTaskEnv  # noqa: E402

TARGET_SINGLE, TARGET_BATCHED = 5_000.0, 100_000.0
SETTINGS = {"clean": EnvConfig(),
            "noisy": EnvConfig(error_rate=0.25, ssre=0.064, wrong_da=0.151, wrong_point=0.136)}


def one_core() -> None:
    """Pin the process to one CPU so the figures are single-core ones."""
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})


def single_rate(config: EnvConfig, steps: int) -> float:
    env = FindTaskEnv(config)
    rng = np.random.default_rng(0)
    obs, info = env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(steps):
        legal = np.flatnonzero(info["action_mask"])
        obs, r, term, trunc, info = env.step(int(legal[rng.integers(len(legal))]))
        if term or trunc:
            obs, info = env.reset()
    return steps / (time.perf_counter() - t0)


def batched_rate(config: EnvConfig, steps: int, n: int) -> float:
    env = BatchedFindTaskEnv(n, config)
    rng = np.random.default_rng(0)
    obs, info = env.reset(seed=0)
    calls = max(1, steps // n)
    t0 = time.perf_counter()
    for _ in range(calls):
        actions = np.argmax(rng.random((n, 9)) * info["action_mask"], axis=1)
        obs, r, term, trunc, info = env.step(actions)
    return calls * n / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=30_000, help="single-env steps per measurement")
    ap.add_argument("--batched-steps", type=int, default=400_000, help="batched env steps per measurement")
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--repeat", type=int, default=3, help="report the best of this many runs")
    args = ap.parse_args(argv)
    one_core()
    print(f"{'env':<22}{'setting':<8}{'steps/s':>12}{'target':>10}  ok")
    ok = True
    for name, config in SETTINGS.items():
        for label, fn, target in (
                ("FindTaskEnv", lambda: single_rate(config, args.steps), TARGET_SINGLE),
                (f"Batched n={args.batch}", lambda: batched_rate(config, args.batched_steps, args.batch),
                 TARGET_BATCHED)):
            rate = max(fn() for _ in range(args.repeat))
            ok &= rate >= target
            print(f"{label:<22}{name:<8}{rate:>12,.0f}{target:>10,.0f}  {'yes' if rate >= target else 'NO'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
