"""Where a rebuild spends its time: Snakemake's `benchmark:` files as one table and one bar plot.

Reads every `<job>.tsv` of FOLDER (what each workflow rule writes to `logs/<corpus>/benchmarks/`)
and writes `timings.csv`, `timings.md` (with per-rule sums) and `timings.png` into --out. The
figures are measurements of one run on one machine, not a deterministic output.
"""

from __future__ import annotations

import argparse
import math
import re
from pathlib import Path

import pandas as pd

from corpus_tools.core.errors import InputError
from corpus_tools.core.tables import atomic_write_bytes, atomic_write_text, staged_dir

#: job-name suffixes the workflow adds to one rule's jobs: seeds, DQN presets, per-stage config writers
_JOB_SUFFIX = re.compile(r"_s\d+$")
_RULE_OF_PREFIX = {"stage_config_": "stage_config", "dqn_cold_": "dqn_cold", "dqn_": "dqn"}
COLUMNS = ("job", "rule", "seconds", "cpu_seconds", "max_rss_mb")


def rule_of(job: str) -> str:
    """The rule a benchmark file's job name belongs to: `dqn_paper_s0` -> `dqn`."""
    for prefix, rule in _RULE_OF_PREFIX.items():
        if job.startswith(prefix):
            return rule
    return _JOB_SUFFIX.sub("", job)


def _number(path: Path, row: dict[str, str], key: str) -> float | None:
    """A numeric column of a benchmark row; None for Snakemake's `NA` or a missing column."""
    value = row.get(key, "NA").strip()
    if value in ("", "NA"):
        return None
    try:
        number = float(value)
    except ValueError:
        raise InputError(path, f"column {key!r} holds {value!r}, not a number") from None
    if not math.isfinite(number) or number < 0:
        raise InputError(path, f"column {key!r} holds {value!r}, not a non-negative number")
    return number


def read_benchmark(path: Path) -> dict[str, object]:
    """One job's figures: the last run recorded in its benchmark file (`--benchmark-repeats`
    writes several lines; the rebuild that just happened is the last)."""
    lines = [line for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
    if len(lines) < 2:
        raise InputError(path, "not a Snakemake benchmark file (a header and at least one row expected)")
    header = lines[0].split("\t")
    if "s" not in header:
        raise InputError(path, "not a Snakemake benchmark file (no 's' column in the header)")
    row = dict(zip(header, lines[-1].split("\t")))
    seconds = _number(path, row, "s")
    if seconds is None:
        raise InputError(path, "no wall time in column 's'")
    return {"job": path.stem, "rule": rule_of(path.stem), "seconds": seconds,
            "cpu_seconds": _number(path, row, "cpu_time"), "max_rss_mb": _number(path, row, "max_rss")}


def read_benchmarks(folder: str | Path) -> pd.DataFrame:
    """Every `*.tsv` of folder, one row per job, slowest first (ties by job name)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(folder, "benchmark folder not found")
    files = sorted(folder.glob("*.tsv"))
    if not files:
        raise InputError(folder, "no benchmark (.tsv) files in folder")
    frame = pd.DataFrame([read_benchmark(p) for p in files], columns=list(COLUMNS))
    return frame.sort_values(["seconds", "job"], ascending=[False, True], kind="stable").reset_index(drop=True)


def per_rule(frame: pd.DataFrame) -> pd.DataFrame:
    """Jobs, summed seconds and CPU seconds, and the largest peak memory of each rule, slowest first."""
    grouped = frame.groupby("rule", sort=True).agg(
        jobs=("job", "size"), seconds=("seconds", "sum"),
        cpu_seconds=("cpu_seconds", lambda s: s.sum(min_count=1)), max_rss_mb=("max_rss_mb", "max"))
    return grouped.reset_index().sort_values(["seconds", "rule"], ascending=[False, True], kind="stable")


def _cell(value: object, digits: int) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}f}"


def timings_markdown(frame: pd.DataFrame) -> str:
    """Per-rule sums, then every job, as Markdown tables."""
    rules = per_rule(frame)
    total = (f"{len(frame)} jobs, {frame['seconds'].sum():.1f} s of job wall time in all (jobs running "
             "side by side overlap, so the run itself took less).")
    lines = ["# Where the rebuild spent its time", "", total, "",
             "| rule | jobs | seconds | CPU seconds | max RSS (MB) |", "|---|---:|---:|---:|---:|"]
    lines += [f"| {r.rule} | {r.jobs} | {r.seconds:.1f} | {_cell(r.cpu_seconds, 1)} | {_cell(r.max_rss_mb, 0)} |"
              for r in rules.itertuples(index=False)]
    lines += ["", "| job | seconds | CPU seconds | max RSS (MB) |", "|---|---:|---:|---:|"]
    lines += [f"| {r.job} | {r.seconds:.2f} | {_cell(r.cpu_seconds, 2)} | {_cell(r.max_rss_mb, 0)} |"
              for r in frame.itertuples(index=False)]
    return "\n".join(lines) + "\n"


def timings_png(frame: pd.DataFrame) -> bytes:
    """Seconds per rule (summed over its jobs), slowest on top."""
    from corpus_tools.core.plotting import new_figure, png_bytes

    rules = per_rule(frame).iloc[::-1]
    fig = new_figure(6.5, 0.3 * len(rules) + 1.2)
    ax = fig.add_subplot()
    ax.barh(rules["rule"], rules["seconds"], color="tab:blue")
    ax.set_xlabel("seconds (wall time, summed over the rule's jobs)")
    ax.set_title("Where the rebuild spent its time")
    return png_bytes(fig)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("folder", type=Path, metavar="FOLDER", help="folder of Snakemake benchmark .tsv files")


def run(args: argparse.Namespace) -> int:
    frame = read_benchmarks(args.folder)
    with staged_dir(args.out, "timings") as tmp:
        atomic_write_text(frame.to_csv(index=False, float_format="%.2f", lineterminator="\n"), tmp / "timings.csv")
        atomic_write_text(timings_markdown(frame), tmp / "timings.md")
        atomic_write_bytes(timings_png(frame), tmp / "timings.png")
    return 0
