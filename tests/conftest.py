"""Shared fixtures: the committed fixture corpus parsed once, a paper-scale synthetic corpus, and
two independent command-line runs of the fixture pipeline (for determinism and fault tests).

Subprocess helpers run `python -m corpus_tools.cli` with the interpreter running the tests, this
checkout first on the import path, one torch thread and the model hub offline, so a stage behaves
as it does under Snakemake.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import pytest

REPO = Path(__file__).resolve().parents[1]

#: `datasets`' cache (train-da's table copies and tokenised splits) in a folder of this test
#: session, not the user's, for in-process stages and subprocesses alike (set before any import).
_DATASETS_CACHE = tempfile.mkdtemp(prefix="corpus-tools-tests-datasets-")
os.environ.setdefault("HF_DATASETS_CACHE", _DATASETS_CACHE)
atexit.register(shutil.rmtree, _DATASETS_CACHE, ignore_errors=True)
FIXTURE_RAW = REPO / "data" / "raw" / "fixture"
TABLE_NAMES = ("sessions", "tasks", "moves", "da_examples")

#: YAML config of the determinism/fault pipeline runs: DAgger kept small (the stage is what
#: is tested here, not the policy it learns).
PIPELINE_CONFIG = "dagger:\n  rollouts: 16\n  eval_rollouts: 40\n"
#: DAgger episodes of the pipeline runs (`train-policy --episodes`).
DAGGER_EPISODES = 3
#: train-da epochs of the pipeline runs (`train-da --epochs`).
DA_EPOCHS = 2
#: fit-simulator epochs of the pipeline runs (`fit-simulator --epochs`).
SIM_EPOCHS = 3
#: episodes recorded to MCAP by the pipeline runs.
RECORD_EPISODES = 5


def copy_workflow(dest: Path) -> Path:
    """The workflow (Snakefile, pipelines/) and the fixture corpus copied into `dest`, so Snakemake's
    `.snakemake/` state and outputs never touch the working tree."""
    shutil.copy(REPO / "Snakefile", dest / "Snakefile")
    shutil.copytree(REPO / "pipelines", dest / "pipelines")
    shutil.copytree(FIXTURE_RAW, dest / "data" / "raw" / "fixture")
    return dest


def cli_env(**extra: str) -> dict[str, str]:
    """Environment of a stage subprocess: this checkout first on the path, one thread, offline."""
    env = dict(os.environ)
    env.update(PYTHONPATH=str(REPO) + os.pathsep + env.get("PYTHONPATH", ""), OMP_NUM_THREADS="1",
               HF_HUB_OFFLINE="1", MPLBACKEND="Agg")
    env.update(extra)
    return env


def cli_command(*args: str | os.PathLike) -> list[str]:
    return [sys.executable, "-m", "corpus_tools.cli", *map(str, args)]


def run_cli(*args: str | os.PathLike, cwd: Path | None = None, timeout: float = 300,
            env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """Run one `corpus-tools` stage in a fresh interpreter and wait for it."""
    return subprocess.run(cli_command(*args), cwd=cwd, env=env or cli_env(), capture_output=True, text=True,
                          timeout=timeout)


def pipeline_stages(raw: Path) -> list[list[str]]:
    """The fixture pipeline as CLI argument lists, paths relative to the run folder (so that paths
    recorded in metrics are the same strings in every run)."""
    return [
        ["parse", str(raw), "--out", "out/proc", "--report", "out/proc/parse_report.json"],
        ["split", "--data", "out/proc/da_examples.parquet", "--out", "out/split", "--seed", "0"],
        ["augment", "--data", "out/split/split.parquet", "--out", "out/da_train.parquet", "--seed", "0"],
        ["train-da", "--data", "out/da_train.parquet", "--out", "out/models/da_classifier",
         "--epochs", str(DA_EPOCHS)],
        ["extract", "--moves", "out/proc/moves.parquet", "--out", "out/models/extractor"],
        ["fit-simulator", "--tables", "out/proc", "--out", "out/models/simulator", "--epochs", str(SIM_EPOCHS)],
        ["train-policy", "--algo", "dagger", "--tables", "out/proc", "--simulator", "out/models/simulator",
         "--config", "config.yaml", "--episodes", str(DAGGER_EPISODES), "--seed", "0", "--out", "out/models/dagger"],
        ["record", "--policy", "expert:out/models/dagger/expert.json", "--simulator", "out/models/simulator",
         "--tables", "out/proc", "--episodes", str(RECORD_EPISODES), "--seed", "0", "--corpus-name", "fixture",
         "--out", "out/mcap/expert_simulated.mcap"],
    ]


#: One interpreter runs every stage in order (imports are paid once per run); the first failing
#: stage ends it with that stage's exit status.
_DRIVER = """
import json, sys
from corpus_tools.cli import main
for argv in json.loads(sys.argv[1]):
    print("== stage", argv[0], file=sys.stderr, flush=True)
    rc = main(argv)
    if rc:
        sys.exit(rc)
"""


@dataclass(frozen=True)
class PipelineRun:
    """One run of the fixture pipeline: its folder (cwd of the run), outputs under `out/`."""

    root: Path
    hash_seed: str

    @property
    def out(self) -> Path:
        return self.root / "out"


def _start_pipeline(run: PipelineRun, log: IO[str]) -> subprocess.Popen:
    run.root.mkdir(parents=True)
    (run.root / "config.yaml").write_text(PIPELINE_CONFIG, encoding="utf-8")
    return subprocess.Popen([sys.executable, "-c", _DRIVER, json.dumps(pipeline_stages(FIXTURE_RAW))],
                            cwd=run.root, env=cli_env(PYTHONHASHSEED=run.hash_seed), stdout=log,
                            stderr=subprocess.STDOUT)


@pytest.fixture(scope="session")
def pipeline_runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[PipelineRun, PipelineRun]:
    """Two runs of parse .. record on the fixture corpus, same config and seeds, in separate
    interpreters with different PYTHONHASHSEED values (so any dependence on set or dict-of-str
    iteration order shows up as a difference). They run concurrently."""
    base = tmp_path_factory.mktemp("pipeline")
    runs = [PipelineRun(base / name, seed) for name, seed in (("run_a", "1"), ("run_b", "2"))]
    with contextlib.ExitStack() as stack:
        logs = [stack.enter_context(open(base / f"{run.root.name}.log", "w", encoding="utf-8")) for run in runs]
        procs = [_start_pipeline(run, log) for run, log in zip(runs, logs)]
        for proc in procs:  # on a timeout (or Ctrl-C) no run is left behind
            stack.callback(lambda proc=proc: proc.poll() is None and proc.kill())
        codes = [proc.wait(timeout=900) for proc in procs]
    for run, rc in zip(runs, codes):
        if rc != 0:
            tail = (base / f"{run.root.name}.log").read_text(encoding="utf-8")[-4000:]
            pytest.fail(f"pipeline run {run.root.name} failed with exit status {rc}:\n{tail}")
    return runs[0], runs[1]


@pytest.fixture(scope="session")
def parsed_fixture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The committed fixture corpus parsed once (folder with the four tables and parse_report.json)."""
    from corpus_tools.cli import main

    out = tmp_path_factory.mktemp("parsed") / "fixture"
    assert main(["parse", str(FIXTURE_RAW), "--out", str(out), "--report", str(out / "parse_report.json")]) == 0
    return out


@pytest.fixture(scope="session")
def paper_corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A paper-scale synthetic corpus (`synth --preset paper`, about 7,600 DA-labelled utterances)."""
    from corpus_tools.cli import main

    raw = tmp_path_factory.mktemp("paper") / "raw"
    assert main(["synth", "--preset", "paper", "--out", str(raw)]) == 0
    assert len(list(raw.glob("*.eaf"))) > 50
    return raw


def visible_files(folder: Path) -> list[Path]:
    """Files under `folder` whose path has no hidden (temporary) component, sorted."""
    return sorted(p for p in folder.rglob("*")
                  if p.is_file() and not any(part.startswith(".") for part in p.relative_to(folder).parts))


def hidden_entries(folder: Path) -> list[Path]:
    """Entries directly in `folder` whose name starts with a dot (temporary files and folders)."""
    return sorted(p for p in folder.iterdir() if p.name.startswith(".")) if folder.is_dir() else []
