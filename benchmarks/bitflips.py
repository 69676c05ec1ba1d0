"""Random single-bit flips of every table kind and of MCAP files, read back by the loaders.

    python benchmarks/bitflips.py [--flips 1000] [--seed 0] [--json]

The fixture corpus is parsed (sessions, tasks, moves, da_examples), split (session_split) and
recorded (one corpus-session MCAP, one simulated recording of the random policy); each file then
gets `--flips` copies with one random bit flipped, read by the loader a stage uses
(`tables.read_df(path, kind)`; `read_mcap` then `read_metadata`). Every flip is one of:
refused (an InputError), unchanged (the same DataFrame and metadata as the original), silently
changed (read without error, different content) or crashed (any other exception: a traceback).
Target: 0 silently changed, 0 crashed.
"""

from __future__ import annotations

import argparse
import json
import random
import shutil
import sys
import tempfile
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import pandas as pd

from corpus_tools.cli import main as cli
from corpus_tools.core.errors import InputError
from corpus_tools.core.mcap_io import read_mcap, read_metadata
from corpus_tools.core.tables import read_df

FIXTURE = Path(__file__).resolve().parents[1] / "data" / "raw" / "fixture"


def build(work: Path) -> dict[str, tuple[Path, Callable[[Path], Any]]]:
    """The files to damage, each with the loader that reads it."""
    assert cli(["parse", str(FIXTURE), "--out", str(work / "tables")]) == 0
    assert cli(["split", "--data", str(work / "tables" / "da_examples.parquet"), "--out", str(work / "split")]) == 0
    assert cli(["record", "--corpus", str(work / "tables"), "--out", str(work / "mcap")]) == 0
    assert cli(["record", "--policy", "random", "--episodes", "3", "--out", str(work / "random.mcap")]) == 0
    files: dict[str, tuple[Path, Callable[[Path], Any]]] = {
        kind: (work / "tables" / f"{kind}.parquet", lambda p, k=kind: read_df(p, k))
        for kind in ("sessions", "tasks", "moves", "da_examples")}
    files["session_split"] = (work / "split" / "session_split.parquet", lambda p: read_df(p, "session_split"))
    mcap = lambda p: (read_mcap(p), read_metadata(p))
    files["mcap corpus session"] = (min((work / "mcap").glob("*.mcap")), mcap)
    files["mcap recording"] = (work / "random.mcap", mcap)
    return files


def same(a: Any, b: Any) -> bool:
    if isinstance(a, tuple):
        return all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, pd.DataFrame):
        return a.columns.tolist() == b.columns.tolist() and a.dtypes.tolist() == b.dtypes.tolist() and a.equals(b)
    return a == b


def flip_all(path: Path, load: Callable[[Path], Any], n: int, rng: random.Random, work: Path) -> Counter[str]:
    original = load(path)
    data = path.read_bytes()
    counts: Counter[str] = Counter()
    target = work / f"flipped{path.suffix}"
    for _ in range(n):
        bit = rng.randrange(len(data) * 8)
        damaged = bytearray(data)
        damaged[bit // 8] ^= 1 << (bit % 8)
        target.write_bytes(bytes(damaged))
        try:
            got = load(target)
        except InputError:
            counts["refused"] += 1
            continue
        except Exception as exc:  # noqa: BLE001 -- a traceback: what the benchmark counts
            counts["crashed"] += 1
            counts[f"crashed: {exc.__class__.__name__}"] += 1
            continue
        counts["unchanged" if same(got, original) else "silently changed"] += 1
    return counts


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--flips", type=int, default=1000, help="flips per file (default 1000)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print the counts as JSON")
    args = parser.parse_args()
    rng = random.Random(args.seed)
    work = Path(tempfile.mkdtemp(prefix="bitflips-"))
    try:
        results = {kind: dict(flip_all(path, load, args.flips, rng, work))
                   for kind, (path, load) in build(work).items()}
    finally:
        shutil.rmtree(work, ignore_errors=True)
    if args.json:
        print(json.dumps(results, indent=1, sort_keys=True))
    else:
        print(f"{'file':<22} {'flips':>6} {'refused':>8} {'unchanged':>10} {'silently changed':>17} {'crashed':>8}")
        for kind, c in results.items():
            print(f"{kind:<22} {args.flips:>6} {c.get('refused', 0):>8} {c.get('unchanged', 0):>10} "
                  f"{c.get('silently changed', 0):>17} {c.get('crashed', 0):>8}")
    bad = sum(c.get("silently changed", 0) + c.get("crashed", 0) for c in results.values())
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
