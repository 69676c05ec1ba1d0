"""The whole fixture pipeline as users run it: `snakemake -j2` end to end in a copy of the
workflow, then a no-op rerun, a one-parameter change that reruns only its stage, and
`snakemake train_da` retraining the classifier alone."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from conftest import copy_workflow

from corpus_tools.core.mcap_io import read_mcap, read_metadata

SNAKEMAKE = Path(sys.executable).parent / "snakemake"
pytestmark = pytest.mark.slow


def _snakemake(workdir: Path, *args: str) -> subprocess.CompletedProcess:
    env = {"OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1", "PATH": f"{Path(sys.executable).parent}:/usr/bin:/bin"}
    if "PYTHONPATH" in os.environ:  # a checkout run without installing it: its stages, not the installed ones
        env["PYTHONPATH"] = os.environ["PYTHONPATH"]
    return subprocess.run([str(SNAKEMAKE), *args], cwd=workdir, capture_output=True, text=True, env=env,
                          timeout=1800)


def _jobs(dry_run_output: str) -> set[str]:
    """Rule names of the jobs a dry run would execute."""
    return {line.split("rule ", 1)[1].rstrip(":") for line in dry_run_output.splitlines()
            if line.startswith("rule ") or line.startswith("localrule ")}


@pytest.fixture(scope="module")
def workflow(tmp_path_factory: pytest.TempPathFactory) -> Path:
    work = copy_workflow(tmp_path_factory.mktemp("workflow"))
    run = _snakemake(work, "-j2")
    assert run.returncode == 0, run.stderr[-4000:]
    return work


def test_end_to_end_outputs(workflow: Path) -> None:
    proc, models, results = (workflow / d / "fixture" for d in ("data/processed", "models", "results"))
    moves = pd.read_parquet(proc / "tables" / "moves.parquet")
    assert len(moves) > 200 and set(moves["speaker"]) == {"ELD", "HEL"}
    da = json.loads((models / "da_classifier" / "metrics.json").read_text())
    assert 0.0 <= da["accuracy"] <= 1.0 and "baseline" in json.dumps(da)
    for seed in (0, 1, 2):
        assert (models / "policy" / f"dagger_s{seed}" / "ckpt_10" / "model.safetensors").is_file()
        assert (models / "policy" / f"dagger_s{seed}" / "final" / "model.safetensors").is_file()
        for name in ("dqn_paper", "dqn_alternative", "dqn_cold"):
            assert (models / "policy" / f"{name}_s{seed}" / "final" / "model.safetensors").is_file()
    table = pd.read_csv(results / "evaluation" / "results.csv")
    assert {"random", "rule", "exhaustive", "expert", "dagger_init", "dqn_warm", "dqn_cold"} <= set(table["policy"])
    assert (results / "evaluation" / "results.md").read_text().startswith("# Policy evaluation")
    assert (results / "fidelity" / "fidelity.png").stat().st_size > 0
    recorded = read_mcap(proc / "mcap" / "expert_simulated.mcap")
    assert {"/eld/utterance", "/hel/action", "/im/state", "/episode"} <= set(recorded["topic"])
    sessions = sorted((proc / "mcap" / "corpus_sessions").glob("*.mcap"))
    assert sessions
    assert {read_metadata(p)["corpus"] for p in sessions} == {"fixture"}  # the corpus's name, not "tables"


def test_timings_cover_every_job(workflow: Path) -> None:
    """Every job wrote its benchmark file, and the timings table lists each one."""
    benchmarks = sorted(p.stem for p in (workflow / "logs/fixture/benchmarks").glob("*.tsv"))
    assert {"parse", "train_da", "evaluate", "dagger_s0", "dqn_paper_s2", "stage_config_parse"} <= set(benchmarks)
    assert len(benchmarks) == 12 + 12 + 12  # stage configs, one-off stages, 4 trainings x 3 seeds
    timings = pd.read_csv(workflow / "results/fixture/timings/timings.csv")
    assert sorted(timings["job"]) == benchmarks and (timings["seconds"] > 0).all()
    assert (workflow / "results/fixture/timings/timings.png").stat().st_size > 0
    report = _snakemake(workflow, "--report", "report.html")
    assert report.returncode == 0, report.stderr[-2000:]
    assert "timings" in (workflow / "report.html").read_text(encoding="utf-8", errors="replace")


def test_no_held_out_session_fits_anything(workflow: Path) -> None:
    """The session split's test sessions never reach the DA classifier's training rows, the
    extractor's lexicon or the simulator's training and validation data."""
    proc, models = workflow / "data/processed/fixture", workflow / "models/fixture"
    split = pd.read_parquet(proc / "split" / "session_split.parquet")
    test = set(split.loc[split["split"] == "test", "session_id"])
    assert test and test < set(split["session_id"])
    da_train = pd.read_parquet(proc / "da_train.parquet")
    assert not set(da_train.loc[da_train["split"] == "train", "session_id"]) & test
    assert set(da_train.loc[da_train["split"] == "test", "session_id"]) == test
    held_out_text = set(da_train.loc[da_train["split"] == "test", "text"])
    fitted_text = set(da_train.loc[da_train["split"] == "train", "text"])
    assert len(held_out_text - fitted_text) > 0  # held-out words exist that training never saw
    extractions = pd.read_parquet(models / "extractor" / "extractions.parquet")
    assert set(extractions.loc[extractions["split"] == "test", "session_id"]) == test
    assert not set(extractions.loc[extractions["split"] == "train", "session_id"]) & test
    sim = json.loads((models / "simulator" / "config.json").read_text())["split"]
    assert set(sim["heldout"]) == test and not (set(sim["train"]) | set(sim["val"])) & test
    fidelity = json.loads((workflow / "results/fixture/fidelity/fidelity.json").read_text())
    assert set(fidelity["heldout_sessions"]) == test


def test_rerun_does_nothing(workflow: Path) -> None:
    run = _snakemake(workflow, "-j2", "-n")
    assert run.returncode == 0
    assert "Nothing to be done" in run.stdout + run.stderr


def test_parameter_change_reruns_only_its_stage(workflow: Path) -> None:
    override = workflow / "override.yaml"
    override.write_text("fidelity:\n  episodes: 50\n")
    run = _snakemake(workflow, "-j2", "-n", "--configfile", str(override))
    assert run.returncode == 0, run.stderr[-2000:]
    assert _jobs(run.stdout) == {"stage_config", "fidelity", "timings", "all"}


def test_dqn_change_leaves_dagger_alone(workflow: Path) -> None:
    override = workflow / "override_dqn.yaml"
    override.write_text("dqn:\n  lr: 0.0005\n")
    run = _snakemake(workflow, "-j2", "-n", "--configfile", str(override))
    assert run.returncode == 0, run.stderr[-2000:]
    assert _jobs(run.stdout) == {"stage_config", "dqn", "dqn_cold", "evaluate", "study_trials", "study", "timings",
                                 "all"}


def test_train_da_alone(workflow: Path) -> None:
    run = _snakemake(workflow, "-j2", "-n", "train_da", "--forcerun", "train_da")
    assert run.returncode == 0, run.stderr[-2000:]
    assert _jobs(run.stdout) == {"train_da"}
