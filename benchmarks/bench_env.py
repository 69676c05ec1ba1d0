"""Steps per second of the Find-task environments on one core: ours vs a baseline checkout.

    OMP_NUM_THREADS=1 python benchmarks/bench_env.py [--baseline DIR] [--simulator DIR]
        [--steps N] [--batched-steps N] [--repeat 3] [--cpu N]

Rows: the gymnasium `FindTaskEnv` (what stable-baselines3 steps), `BatchedFindTaskEnv` at
n = 1024 and 4096, and gymnasium's `SyncVectorEnv` of `--sync-n` single envs (the generic
peer of the batched env), each clean (no noise, no error injection) and noisy (error
injection 0.25, the user study's perception noise), with the rule-based ELD; with
`--simulator DIR` (a `fit-simulator` folder) also the single env and n = 4096 noisy with the
behaviour-cloned ELD. Actions are random legal ones (from info["action_mask"]); single
envs reset as episodes end, batched ones autoreset; construction and the first reset are
not timed.

Every figure is measured in a fresh interpreter pinned to one CPU (`--cpu`, default the first
allowed); with `--baseline DIR`
(a checkout of the baseline commit, e.g. `git worktree add --detach ../base d48641b`) the
same measurement runs on that code too, interleaved with ours, and the table shows the
ratio. Figures are the best of `--repeat` runs and use the process's CPU time (so that
other load on a shared machine does not count as env time). Targets: single env >= 5,000 steps/s,
batched n = 4096 noisy >= 1,000,000 steps/s.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from pinning import pin_to_one_core

ROOT = Path(__file__).resolve().parents[1]
NOISY = {"error_rate": 0.25, "ssre": 0.064, "wrong_da": 0.151, "wrong_point": 0.136}
TARGET_SINGLE, TARGET_BATCHED = 5_000.0, 1_000_000.0


# --------------------------------------------------------------------------- worker (one measurement)

def measure(kind: str, setting: str, n: int, steps: int, simulator: str | None) -> float:
    """Steps per second of one configuration, on whichever corpus_tools is first on sys.path."""
    import numpy as np

    from corpus_tools.env.find_task import BatchedFindTaskEnv, EnvConfig, FindTaskEnv

    config = EnvConfig(**(NOISY if setting == "noisy" else {}))
    user = inventory = None
    if simulator:
        from corpus_tools.simulator.bc_user import BCUser

        user = BCUser.load(simulator)
        inventory = user.inventory
    rng = np.random.default_rng(0)
    if kind == "single":
        env = FindTaskEnv(config, inventory, user)
        _, info = env.reset(seed=0)
        t0 = time.process_time()
        for _ in range(steps):
            legal = np.flatnonzero(info["action_mask"])
            _, _, term, trunc, info = env.step(int(legal[rng.integers(len(legal))]))
            if term or trunc:
                _, info = env.reset()
        return steps / (time.process_time() - t0)
    if kind == "sync":
        from gymnasium.vector import SyncVectorEnv

        env = SyncVectorEnv([lambda: FindTaskEnv(config, inventory, user) for _ in range(n)])
    else:
        env = BatchedFindTaskEnv(n, config, inventory, user)
    _, info = env.reset(seed=0)
    calls = max(1, steps // n)
    t0 = time.process_time()
    for _ in range(calls):
        actions = np.argmax(rng.random((n, 9)) * info["action_mask"], axis=1)
        _, _, _, _, info = env.step(actions)
    return calls * n / (time.process_time() - t0)


def worker(args: argparse.Namespace) -> int:
    sys.path.insert(0, args.code)
    pin_to_one_core(args.cpu)
    print(json.dumps(measure(args.kind, args.setting, args.n, args.steps, args.simulator)))
    return 0


# --------------------------------------------------------------------------- driver

def run_worker(code: Path, kind: str, setting: str, n: int, steps: int, simulator: str | None,
               cpu: int | None) -> float:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--code", str(code), "--kind", kind,
           "--setting", setting, "--n", str(n), "--steps", str(steps)]
    if simulator:
        cmd += ["--simulator", simulator]
    if cpu is not None:
        cmd += ["--cpu", str(cpu)]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(code)}
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"benchmark worker failed ({code}): {out.stderr.strip().splitlines()[-1:]}")
    return float(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", type=Path, help="a checkout of the baseline commit to compare with")
    ap.add_argument("--simulator", help="a fit-simulator folder: add rows with the behaviour-cloned ELD")
    ap.add_argument("--steps", type=int, default=20_000, help="single-env steps per measurement")
    ap.add_argument("--batched-steps", type=int, default=400_000, help="batched env steps per measurement")
    ap.add_argument("--sync-n", type=int, default=8, help="single envs in the SyncVectorEnv peer")
    ap.add_argument("--repeat", type=int, default=3, help="report the best of this many runs")
    ap.add_argument("--cpu", type=int, help="the core to pin every measurement to (default: the first allowed)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--code", default=str(ROOT), help=argparse.SUPPRESS)
    ap.add_argument("--kind", help=argparse.SUPPRESS)
    ap.add_argument("--setting", help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, default=1, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        return worker(args)
    rows: list[tuple[str, str, str, int, int, str | None, float | None]] = []
    for setting in ("clean", "noisy"):
        rows += [("FindTaskEnv", "single", setting, 1, args.steps, None, TARGET_SINGLE),
                 (f"SyncVectorEnv n={args.sync_n}", "sync", setting, args.sync_n, args.steps, None, None),
                 ("Batched n=1024", "batched", setting, 1024, args.batched_steps, None, None),
                 ("Batched n=4096", "batched", setting, 4096, args.batched_steps, None,
                  TARGET_BATCHED if setting == "noisy" else None)]
    if args.simulator:
        rows += [("FindTaskEnv (BC user)", "single", "noisy", 1, args.steps, args.simulator, TARGET_SINGLE),
                 ("Batched n=4096 (BC user)", "batched", "noisy", 4096, args.batched_steps, args.simulator, None)]
    codes = [ROOT] + ([args.baseline.resolve()] if args.baseline else [])
    head = f"{'env':<26}{'setting':<8}{'ours':>12}"
    if args.baseline:
        head += f"{'baseline':>12}{'ratio':>8}"
    print(head + f"{'target':>12}  ok")
    ok = True
    for label, kind, setting, n, steps, sim, target in rows:
        best = [0.0] * len(codes)
        for _ in range(args.repeat):  # interleaved: ours, baseline, ours, baseline, ...
            for i, code in enumerate(codes):
                best[i] = max(best[i], run_worker(code, kind, setting, n, steps, sim, args.cpu))
        line = f"{label:<26}{setting:<8}{best[0]:>12,.0f}"
        if args.baseline:
            line += f"{best[1]:>12,.0f}{best[0] / best[1]:>7.1f}x"
        if target is None:
            line += f"{'-':>12}"
        else:
            ok &= best[0] >= target
            line += f"{target:>12,.0f}  {'yes' if best[0] >= target else 'NO'}"
        print(line, flush=True)
    print(f"load average at the end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
