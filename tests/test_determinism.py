"""Determinism: two runs of the fixture pipeline (parse, split, augment, train-da, extract,
fit-simulator, train-policy dagger, record) with the same config and seeds, in separate
interpreters with different PYTHONHASHSEED values, write byte-identical outputs: every Parquet
table, model weights, tokenizer, JSON, CSV, PNG and MCAP file.

The only differences allowed are wall-clock measurements, listed exactly in WALL_TIME_KEYS:
they time the run on this machine and are not a function of the inputs.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from conftest import TABLE_NAMES, PipelineRun, visible_files

from corpus_tools.cli import main
from corpus_tools.core.tables import read_df

#: file (relative to the run's out/) -> top-level keys ignored when comparing it.
#:   models/da_classifier/metrics.json "wall_time_s": seconds train-da took (time.perf_counter)
#:   models/simulator/metrics.json     "wall_time_s": seconds fit-simulator's training took
WALL_TIME_KEYS: dict[str, frozenset[str]] = {
    "models/da_classifier/metrics.json": frozenset({"wall_time_s"}),
    "models/simulator/metrics.json": frozenset({"wall_time_s"}),
}

#: outputs each run must have produced (a stage that silently wrote nothing would compare equal)
EXPECTED = [
    *(f"proc/{t}.parquet" for t in TABLE_NAMES), "proc/parse_report.json", "split/split.parquet",
    "da_train.parquet", "models/da_classifier/model.safetensors", "models/da_classifier/metrics.json",
    "models/da_classifier/baseline.json", "models/extractor/lexicon.json", "models/simulator/model.safetensors",
    "models/simulator/metrics.json", "models/dagger/expert.json", "models/dagger/metrics.json",
    "models/dagger/ckpt_03/model.safetensors", "mcap/expert_simulated.mcap",
]


def relative_files(run: PipelineRun) -> list[str]:
    return [p.relative_to(run.out).as_posix() for p in visible_files(run.out)]


def without(data: dict[str, Any], keys: frozenset[str]) -> dict[str, Any]:
    return {k: v for k, v in data.items() if k not in keys}


def test_both_runs_wrote_every_stage_output(pipeline_runs: tuple[PipelineRun, PipelineRun]) -> None:
    for run in pipeline_runs:
        files = set(relative_files(run))
        assert set(EXPECTED) <= files, sorted(set(EXPECTED) - files)
        assert len(read_df(run.out / "da_train.parquet", "da_examples")) > \
            len(read_df(run.out / "proc" / "da_examples.parquet", "da_examples"))  # augmentation added rows


def test_same_files_byte_identical(pipeline_runs: tuple[PipelineRun, PipelineRun]) -> None:
    a, b = pipeline_runs
    assert a.hash_seed != b.hash_seed
    files = relative_files(a)
    assert files == relative_files(b)
    different = [f for f in files if f not in WALL_TIME_KEYS and (a.out / f).read_bytes() != (b.out / f).read_bytes()]
    assert different == []


def test_metrics_identical_apart_from_wall_time(pipeline_runs: tuple[PipelineRun, PipelineRun]) -> None:
    a, b = pipeline_runs
    for name, keys in WALL_TIME_KEYS.items():
        ma, mb = (json.loads((run.out / name).read_text(encoding="utf-8")) for run in (a, b))
        for key in keys:  # the ignored keys exist and are what they claim to be
            assert isinstance(ma[key], (int, float)) and ma[key] >= 0, (name, key)
        assert without(ma, keys) == without(mb, keys), name


def test_a_different_seed_changes_the_output(pipeline_runs: tuple[PipelineRun, PipelineRun], tmp_path: Path) -> None:
    """Control: the comparison can fail. The split with another seed differs from the runs' split."""
    run = pipeline_runs[0]
    assert main(["split", "--data", str(run.out / "proc" / "da_examples.parquet"), "--out", str(tmp_path),
                 "--seed", "1"]) == 0
    ours = read_df(tmp_path / "split.parquet", "da_examples")["split"].tolist()
    theirs = read_df(run.out / "split" / "split.parquet", "da_examples")["split"].tolist()
    assert ours != theirs


def test_rerun_in_one_interpreter_is_identical(pipeline_runs: tuple[PipelineRun, PipelineRun],
                                               parsed_fixture: Path, tmp_path: Path) -> None:
    """parse and split again inside this (long-lived, already used) interpreter: same bytes, so the
    stages do not depend on state left over from earlier work in the process."""
    run = pipeline_runs[0]
    split = tmp_path / "split"
    assert main(["split", "--data", str(parsed_fixture / "da_examples.parquet"), "--out", str(split),
                 "--seed", "0"]) == 0
    pairs = [(parsed_fixture / f"{t}.parquet", run.out / "proc" / f"{t}.parquet") for t in TABLE_NAMES]
    pairs += [(parsed_fixture / "parse_report.json", run.out / "proc" / "parse_report.json"),
              (split / "split.parquet", run.out / "split" / "split.parquet")]
    for ours, theirs in pairs:
        assert ours.read_bytes() == theirs.read_bytes(), ours.name
