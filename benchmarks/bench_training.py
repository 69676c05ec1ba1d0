"""Wall time of DAgger (25 iterations) and of a full evaluation run: this tree vs a baseline checkout.

    python benchmarks/bench_training.py --baseline BASE_CHECKOUT [--repeats 2] [--episodes 1000]
        [--tasks dagger evaluate] [--cpu N]

BASE_CHECKOUT is another checkout of the project (e.g. `git worktree add --detach ../base d48641b`,
the commit before batched training). Each measurement runs in a fresh subprocess whose
PYTHONPATH points at one tree, pinned to one core (`--cpu`, default the first allowed) with one
torch thread; torch's one-time lazy imports are paid before the clock starts. Times are the
process's CPU seconds (so that other work on a shared core does not count). The trees
alternate (baseline, ours, baseline, ...) `--repeats` times and the table shows the best time
of each.

1. DAgger: `train_dagger` with the default `DAggerConfig` (25 iterations of 64 rollouts, 4 epochs
   of minibatches of 128 on the aggregated data, greedy evaluation of 200 dialogues per
   iteration) on the expert of the baseline checkout's fixture corpus (both parsers read it).
2. Evaluation: `evaluate_policies` as `corpus-tools evaluate` runs it with the default
   `EvalConfig` (3 runs x --episodes episodes per policy and condition, all episodes of a run
   played at once) for random, rule, the corpus expert and a DAgger checkpoint (the first
   baseline DAgger run's iteration 10, the same file for both trees) under the clean,
   user-study, deaf and oracle conditions (end to end needs trained perception: not here).
   The results of both trees must be identical (same seeds, same policies) where both score
   responses the same way (trees before the held-out eligible sets do not); the script
   prints whether they are. With `--tasks evaluate` alone the baseline's DAgger still runs
   once (untimed) to write that checkpoint.
Targets: each >= 10x faster than the baseline.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pinning import pin_to_one_core

ROOT = Path(__file__).resolve().parents[1]
TARGET_RATIO = 10.0


def child(task: str, folder: Path, episodes: int, fixture: Path, cpu: int | None = None) -> dict:
    """One measurement in this process (the tree on PYTHONPATH) on the corpus at `fixture`, pinned
    to `cpu` (default the first allowed); returns CPU seconds and a digest."""
    pin_to_one_core(cpu)
    import numpy as np
    import torch

    torch.set_num_threads(1)
    torch.optim.Adam([torch.zeros(1, requires_grad=True)], fused=True)  # pay torch's lazy imports
    from corpus_tools.core.config import CorpusConfig
    from corpus_tools.corpus.parse import parse_corpus
    from corpus_tools.dialogue.replay import replay_corpus
    from corpus_tools.policy.policies import CorpusExpert

    tables = parse_corpus(fixture, CorpusConfig())
    expert = CorpusExpert.fit(replay_corpus(tables["moves"], tables["tasks"]))
    if task == "dagger":
        from corpus_tools.policy.dagger import DAggerConfig, train_dagger

        t0 = time.process_time()
        result = train_dagger(expert, DAggerConfig(), folder)
        seconds = time.process_time() - t0
        last = result.history[-1]
        return {"seconds": seconds, "summary": f"final greedy success {last['eval_success']:.3f}, "
                                               f"train accuracy {last['train_accuracy']:.3f}"}
    from corpus_tools.evaluation.evaluate import EvalConfig, evaluate_policies
    from corpus_tools.policy.policies import load_policy

    expert.save(folder / "expert.json")
    specs = {"random": "random", "rule": "rule", "expert": f"expert:{folder / 'expert.json'}",
             "dagger": f"qnet:{folder / 'ckpt_10'}"}
    policies = {name: [load_policy(spec)] for name, spec in specs.items()}
    cfg = EvalConfig(episodes=episodes)
    try:  # held-out eligible sets (the expert's own counts stand in: a lookup of the same cost)
        from corpus_tools.evaluation.evaluate import Reference

        scoring = Reference(expert, expert)
    except ImportError:  # a baseline from before them scores against the expert itself
        scoring = expert
    t0 = time.process_time()
    results, seen = evaluate_policies(policies, scoring, cfg)
    seconds = time.process_time() - t0
    flat = [[r.policy, r.condition, [{k: None if math.isnan(v) else round(float(v), 12) for k, v in sorted(run.items())}
                                     for run in r.runs]] for r in results]
    blob = json.dumps([flat, sorted(seen.items())]).encode()
    success = np.mean([run["success"] for r in results if r.condition == "user-study" for run in r.runs])
    return {"seconds": seconds, "digest": hashlib.sha256(blob).hexdigest()[:16],
            "summary": f"{len(results)} (policy, condition) cells, mean user-study success {success:.3f}"}


def measure(tree: Path, task: str, folder: Path, episodes: int, fixture: Path, cpu: int | None) -> dict:
    """Run `child` in a subprocess with `tree` first on the path (started outside both trees, so
    that the working directory does not shadow it)."""
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1"}
    code = ("import json, sys; from pathlib import Path; sys.path.insert(0, sys.argv[1]); "
            "import corpus_tools, bench_training as b; "
            "assert Path(corpus_tools.__file__).resolve().is_relative_to(Path(sys.argv[2]).resolve()); "
            "print(json.dumps(b.child(sys.argv[3], Path(sys.argv[4]), int(sys.argv[5]), Path(sys.argv[6]), "
            "None if sys.argv[7] == '-' else int(sys.argv[7]))))")
    out = subprocess.run([sys.executable, "-c", code, str(ROOT / "benchmarks"), str(tree), task, str(folder),
                          str(episodes), str(fixture), "-" if cpu is None else str(cpu)],
                         env=env, cwd=folder.parent, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=Path, required=True, help="checkout of the baseline commit")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=1000, help="evaluation episodes per run and condition")
    parser.add_argument("--tasks", nargs="+", choices=("dagger", "evaluate"), default=["dagger", "evaluate"])
    parser.add_argument("--cpu", type=int, help="the core to pin every measurement to (default: the first allowed)")
    args = parser.parse_args()
    trees = {"baseline": args.baseline.resolve(), "ours": ROOT}
    fixture = trees["baseline"] / "data" / "raw" / "fixture"  # both parsers read the baseline's fixture
    rows: dict[tuple[str, str], list[dict]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        folders = {name: Path(tmp) / name for name in trees}
        if "dagger" in args.tasks:
            for _ in range(args.repeats):
                for name, tree in trees.items():
                    rows.setdefault(("dagger", name), []).append(
                        measure(tree, "dagger", folders[name], 0, fixture, args.cpu))
        else:  # the evaluation's checkpoint
            measure(trees["baseline"], "dagger", folders["baseline"], 0, fixture, args.cpu)
        shared = folders["baseline"]  # both trees evaluate the baseline's DAgger checkpoint
        if "evaluate" in args.tasks:
            for _ in range(args.repeats):
                for name, tree in trees.items():
                    rows.setdefault(("evaluate", name), []).append(
                        measure(tree, "evaluate", shared, args.episodes, fixture, args.cpu))
    print(f"load average at the end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"{'task':<52}{'tree':<10}{'best CPU s':>11}{'all s':>22}  result")
    for (task, name), runs in rows.items():
        label = ("DAgger, 25 iterations (default config)" if task == "dagger"
                 else f"evaluation, 4 policies x 4 conditions x 3 x {args.episodes}")
        times = " ".join(f"{r['seconds']:.2f}" for r in runs)
        print(f"{label:<52}{name:<10}{min(r['seconds'] for r in runs):>11.2f}{times:>22}  {runs[0]['summary']}")
    for task in args.tasks:
        ratio = min(r["seconds"] for r in rows[(task, "baseline")]) / min(r["seconds"] for r in rows[(task, "ours")])
        print(f"{task}: baseline / ours = {ratio:.2f}x (target >= {TARGET_RATIO:.0f}x: "
              f"{'met' if ratio >= TARGET_RATIO else 'MISSED'})")
    if "evaluate" in args.tasks:
        digests = {r["digest"] for name in trees for r in rows[("evaluate", name)]}
        print(f"evaluation results identical across trees and repeats: {'yes' if len(digests) == 1 else 'NO'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
