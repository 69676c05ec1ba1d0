"""Time `parse_corpus` on a paper-scale corpus (about 7,600 DA-labelled utterances), on one core.

    python benchmarks/bench_parse.py [--raw DIR] [--repeat N] [--compare]

Without --raw a corpus is generated in a temporary folder: with the synthetic
generator (`corpus-tools synth --preset paper`) when the package has it, else by
replicating the hand-built test session of tests/eaf_builder.py. --compare also
times pympi-ling reading the same files (parse the XML and fetch every tier's
annotations, without validation or move grouping) and prints the ratio.
Target: under 5 s for the paper-scale corpus.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from corpus_tools.core.config import CorpusConfig  # noqa: E402
from corpus_tools.corpus.parse import parse_corpus_summary  # noqa: E402

TARGET_S = 5.0


def one_core() -> None:
    """Pin the process to one CPU so the figure is a single-core one."""
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})


def build_corpus(out: Path, sessions: int = 80, tasks_per_session: int = 16) -> str:
    """Write a paper-scale corpus into `out`; returns how it was made."""
    if importlib.util.find_spec("corpus_tools.corpus.synth") is not None:
        subprocess.run([sys.executable, "-m", "corpus_tools.cli", "synth", "--preset", "paper", "--out", str(out)],
                       check=True, cwd=ROOT)
        return "corpus-tools synth --preset paper"
    sys.path.insert(0, str(ROOT / "tests"))
    from eaf_builder import EafBuilder, sample_session

    for s in range(sessions):
        b = EafBuilder()
        for t in range(tasks_per_session):
            sample_session(b, offset_ms=t * 21_000)
        b.write(out / f"session{s:03d}.eaf")
    return f"tests/eaf_builder.py sample session x {sessions * tasks_per_session}"


def best_of(repeat: int, fn: Callable[[], object]) -> tuple[float, object]:
    best, result = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best, result


def pympi_read(files: list[Path]) -> int:
    """The peer: pympi-ling loads each file and fetches every tier's annotations."""
    from pympi.Elan import Eaf

    n = 0
    for f in files:
        eaf = Eaf(str(f))
        for tier in eaf.get_tier_names():
            if eaf.tiers[tier][1]:
                n += len(eaf.get_ref_annotation_data_for_tier(tier))
            else:
                n += len(eaf.get_annotation_data_for_tier(tier))
    return n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--raw", type=Path, help="folder of .eaf files (default: generate a paper-scale corpus)")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs; the best is reported")
    ap.add_argument("--compare", action="store_true", help="also time pympi-ling on the same files")
    args = ap.parse_args(argv)
    one_core()
    with tempfile.TemporaryDirectory(prefix="bench-parse-") as tmp:
        raw, source = args.raw, f"--raw {args.raw}"
        if raw is None:
            raw = Path(tmp) / "raw"
            raw.mkdir()
            source = build_corpus(raw)
        files = sorted(raw.glob("*.eaf"))
        megabytes = sum(f.stat().st_size for f in files) / 1e6
        seconds, (tables, summary) = best_of(args.repeat, lambda: parse_corpus_summary(raw, CorpusConfig()))
        moves = len(tables["moves"])
        print(f"corpus: {source} ({megabytes:.1f} MB), one core, best of {args.repeat}")
        print(f"{'reader':<14} {'files':>6} {'utterances':>11} {'moves':>7} {'seconds':>8} {'moves/s':>9}")
        print(f"{'corpus-tools':<14} {len(files):>6} {summary.utterances:>11} {moves:>7} {seconds:>8.3f} "
              f"{moves / seconds:>9.0f}")
        if args.compare:
            peer_s, n_ann = best_of(args.repeat, lambda: pympi_read(files))
            print(f"{'pympi-ling':<14} {len(files):>6} {'-':>11} {'-':>7} {peer_s:>8.3f} {'-':>9}"
                  f"   ({n_ann} annotations read, no validation)")
            print(f"corpus-tools / pympi-ling time ratio: {seconds / peer_s:.2f}")
        print(f"target < {TARGET_S:.0f} s: {'met' if seconds < TARGET_S else 'MISSED'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
