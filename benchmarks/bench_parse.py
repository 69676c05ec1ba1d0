"""Time `parse_corpus` on a paper-scale corpus (about 7,600 DA-labelled utterances), on one core.

    python benchmarks/bench_parse.py [--raw DIR] [--repeat N] [--compare]

Without --raw a corpus is generated in a temporary folder: with the synthetic
generator (`corpus-tools synth --preset paper --seed 7`, the corpus of
pipelines/config/paper.yaml) when the package has it, else by
replicating the hand-built test session of tests/eaf_builder.py. --compare also
times pympi-ling reading the same files, twice: loading each file only, and loading it
and fetching every tier's annotations (neither validates nor groups moves), and prints
the ratios. The readers take turns, round after round, so a busy machine slows them
alike; the best round of each is reported. Targets: under 5 s for the paper-scale
corpus, and a time ratio to pympi-ling of at most 1.0.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

from pinning import pin_to_one_core

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from corpus_tools.core.config import CorpusConfig  # noqa: E402
from corpus_tools.corpus.parse import parse_corpus_summary  # noqa: E402

TARGET_S = 5.0


def build_corpus(out: Path, sessions: int = 80, tasks_per_session: int = 16) -> str:
    """Write a paper-scale corpus into `out`; returns how it was made."""
    if importlib.util.find_spec("corpus_tools.corpus.synth") is not None:
        subprocess.run([sys.executable, "-m", "corpus_tools.cli", "synth", "--preset", "paper", "--seed", "7",
                        "--out", str(out)], check=True, cwd=ROOT)
        return "corpus-tools synth --preset paper --seed 7 (the paper config's corpus)"
    sys.path.insert(0, str(ROOT / "tests"))
    from eaf_builder import EafBuilder, sample_session

    for s in range(sessions):
        b = EafBuilder()
        for t in range(tasks_per_session):
            sample_session(b, offset_ms=t * 21_000)
        b.write(out / f"session{s:03d}.eaf")
    return f"tests/eaf_builder.py sample session x {sessions * tasks_per_session}"


def interleaved(repeat: int, readers: dict[str, Callable[[], object]]) -> dict[str, tuple[float, object]]:
    """Best time (and last result) of each reader over `repeat` rounds, one run of each per round."""
    best: dict[str, tuple[float, object]] = {name: (float("inf"), None) for name in readers}
    for _ in range(repeat):
        for name, fn in readers.items():
            t0 = time.perf_counter()
            result = fn()
            best[name] = (min(best[name][0], time.perf_counter() - t0), result)
    return best


def pympi_load(files: list[Path]) -> int:
    """The peer, reading only: pympi-ling loads each file into its tier dictionaries."""
    from pympi.Elan import Eaf

    return sum(len(Eaf(str(f)).tiers) for f in files)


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
    pin_to_one_core()
    with tempfile.TemporaryDirectory(prefix="bench-parse-") as tmp:
        raw, source = args.raw, f"--raw {args.raw}"
        if raw is None:
            raw = Path(tmp) / "raw"
            raw.mkdir()
            source = build_corpus(raw)
        files = sorted(raw.glob("*.eaf"))
        megabytes = sum(f.stat().st_size for f in files) / 1e6
        readers: dict[str, Callable[[], object]] = {"corpus-tools": lambda: parse_corpus_summary(raw, CorpusConfig())}
        if args.compare:
            readers["pympi-ling load"] = lambda: pympi_load(files)
            readers["pympi-ling read"] = lambda: pympi_read(files)
        best = interleaved(args.repeat, readers)
        seconds, (tables, summary) = best["corpus-tools"]
        moves = len(tables["moves"])
        print(f"corpus: {source} ({megabytes:.1f} MB), one core, best of {args.repeat} interleaved rounds")
        print(f"{'reader':<16} {'files':>6} {'utterances':>11} {'moves':>7} {'seconds':>8} {'moves/s':>9}  validates")
        print(f"{'corpus-tools':<16} {len(files):>6} {summary.utterances:>11} {moves:>7} {seconds:>8.3f} "
              f"{moves / seconds:>9.0f}  yes")
        if args.compare:
            load_s = best["pympi-ling load"][0]
            read_s, n_ann = best["pympi-ling read"]
            print(f"{'pympi-ling load':<16} {len(files):>6} {'-':>11} {'-':>7} {load_s:>8.3f} {'-':>9}  no")
            print(f"{'pympi-ling read':<16} {len(files):>6} {'-':>11} {'-':>7} {read_s:>8.3f} {'-':>9}  no"
                  f"   ({n_ann} annotations fetched)")
            print(f"corpus-tools / pympi-ling time ratio: {seconds / read_s:.2f} (load and fetch), "
                  f"{seconds / load_s:.2f} (load only); target <= 1.0: "
                  f"{'met' if seconds <= min(load_s, read_s) else 'MISSED'}")
        print(f"target < {TARGET_S:.0f} s: {'met' if seconds < TARGET_S else 'MISSED'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
