"""The fixture pipeline's first run against its second: a fresh clone, `snakemake -j2` with a cold
page cache, then again warm, and where each job's wall time goes.

    python benchmarks/bench_first_run.py [--venv .venv] [--keep DIR]

Both runs start from a fresh `git clone` of this checkout's HEAD with no outputs (its code first on
PYTHONPATH, the venv's packages otherwise); the cold run
first drops the page cache (`/proc/sys/vm/drop_caches`, needs root; without it the run is only
"fresh clone, warm cache", and the table says so), so torch, transformers, WordNet and the venv are
read from disk as on a new machine. Per job it prints wall and CPU seconds (Snakemake's benchmark
files) in both runs, and per stage module the cost of importing it cold and warm (a fresh
interpreter each, `python -c "import MODULE"`), so the table shows how much of a job's wall time
is imports, and how much waiting for the disk (cold wall − warm wall).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from corpus_tools.core.stages import STAGES  # noqa: E402
from corpus_tools.evaluation.timings import read_benchmarks  # noqa: E402


def drop_page_cache() -> bool:
    """Write back and drop the page cache; False where that is not allowed (not root)."""
    try:
        subprocess.run(["sync"], check=True)
        Path("/proc/sys/vm/drop_caches").write_text("3\n")
        return True
    except OSError:
        return False


def clone(dest: Path) -> Path:
    subprocess.run(["git", "clone", "--quiet", str(REPO), str(dest)], check=True)
    return dest


def run_pipeline(root: Path, venv: Path, cold: bool) -> tuple[float, bool, pd.DataFrame]:
    """(wall seconds of `snakemake -j2`, whether the cache was dropped, the jobs' benchmark rows)."""
    env = {**os.environ, "PATH": f"{venv / 'bin'}{os.pathsep}{os.environ['PATH']}", "PYTHONPATH": str(root),
           "OMP_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1", "TOKENIZERS_PARALLELISM": "false"}
    dropped = drop_page_cache() if cold else False
    start = time.perf_counter()
    proc = subprocess.run([str(venv / "bin" / "snakemake"), "-j2", "--quiet"], cwd=root, env=env,
                          capture_output=True, text=True)
    wall = time.perf_counter() - start
    if proc.returncode:
        sys.exit(f"snakemake failed in {root}:\n{proc.stderr[-3000:]}")
    return wall, dropped, read_benchmarks(root / "logs" / "fixture" / "benchmarks")


def import_seconds(venv: Path, module: str, cold: bool) -> float:
    """Wall seconds of a fresh interpreter importing `module` (cold: page cache dropped first)."""
    if cold:
        drop_page_cache()
    start = time.perf_counter()
    subprocess.run([str(venv / "bin" / "python"), "-c", f"import {module}"], check=True, cwd=REPO,
                   env={**os.environ, "OMP_NUM_THREADS": "1"})
    return time.perf_counter() - start


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--venv", type=Path, default=REPO / ".venv", help="virtual environment with the project installed")
    ap.add_argument("--keep", type=Path, help="keep the two clones in this folder (default: a temporary one)")
    args = ap.parse_args()
    base = args.keep or Path(tempfile.mkdtemp(prefix="first-run-"))
    base.mkdir(parents=True, exist_ok=True)
    results = {}
    for name, cold in (("cold", True), ("warm", False)):
        root = base / name
        shutil.rmtree(root, ignore_errors=True)
        results[name] = run_pipeline(clone(root), args.venv, cold)
    (cold_wall, dropped, cold_jobs), (warm_wall, _, warm_jobs) = results["cold"], results["warm"]
    jobs = cold_jobs.merge(warm_jobs, on="job", suffixes=("_cold", "_warm"))
    cols = ["job", "wall_s_cold", "cpu_s_cold", "wall_s_warm", "cpu_s_warm"]
    jobs = jobs.rename(columns={"seconds_cold": "wall_s_cold", "seconds_warm": "wall_s_warm",
                                "cpu_seconds_cold": "cpu_s_cold", "cpu_seconds_warm": "cpu_s_warm"})
    jobs = jobs[cols].sort_values("wall_s_cold", ascending=False)
    print(f"fixture `snakemake -j2` from a fresh clone: cold {cold_wall:.1f} s"
          f"{'' if dropped else ' (page cache NOT dropped: not root)'}, warm {warm_wall:.1f} s, "
          f"ratio {cold_wall / warm_wall:.2f}")
    print(f"job wall time: cold {jobs['wall_s_cold'].sum():.1f} s, warm {jobs['wall_s_warm'].sum():.1f} s; "
          f"CPU {jobs['cpu_s_cold'].sum():.1f} s / {jobs['cpu_s_warm'].sum():.1f} s\n")
    print(jobs.to_markdown(index=False, floatfmt=".1f"))
    modules = sorted({stage.module for stage in STAGES})
    rows = [{"module": m, "import_cold_s": import_seconds(args.venv, m, True),
             "import_warm_s": import_seconds(args.venv, m, False)} for m in modules]
    print("\nimporting each stage module in a fresh interpreter:\n")
    print(pd.DataFrame(rows).sort_values("import_cold_s", ascending=False).to_markdown(index=False, floatfmt=".2f"))
    if args.keep is None:
        shutil.rmtree(base, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
