"""The Snakemake workflow: dry-runs of the whole chain with the default (fixture) config, the
paper config and the SLURM profile succeed; `snakemake --lint` is clean; every rule declares a
log, a benchmark file, threads and resources (mem_mb, runtime), which the SLURM executor turns
into sbatch requests.

Snakemake runs on a copy of the workflow (Snakefile, pipelines/, the fixture corpus) in a
temporary folder, so its `.snakemake/` state never touches the working tree.
"""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import copy_workflow

SNAKEMAKE = Path(sys.executable).parent / "snakemake"
#: rules every full dry-run must schedule (synth only where the config asks for a synthetic corpus)
CORE_RULES = {"stage_config", "parse", "split", "augment", "train_da", "extract", "fit_simulator", "fidelity",
              "record_expert", "record_corpus", "dagger", "dqn", "dqn_cold", "evaluate", "timings", "all"}
#: target-only rules: they run nothing, so they need no log, threads or resources
TARGET_RULES = {"all"}

pytestmark = pytest.mark.skipif(not SNAKEMAKE.is_file(), reason="snakemake is not installed in this environment")


@pytest.fixture(scope="module")
def workflow(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of the workflow and the fixture corpus (what a dry-run reads)."""
    return copy_workflow(tmp_path_factory.mktemp("workflow"))


def snakemake(workflow: Path, *args: str) -> subprocess.CompletedProcess:
    cmd = [str(SNAKEMAKE), "--snakefile", str(workflow / "Snakefile"), "--directory", str(workflow), *args]
    return subprocess.run(cmd, cwd=workflow, capture_output=True, text=True, timeout=300)


def scheduled_jobs(output: str) -> dict[str, list[str]]:
    """rule name -> the indented detail lines of each of its jobs in a dry-run printout."""
    jobs: dict[str, list[str]] = {}
    current: list[str] | None = None
    for line in output.splitlines():
        match = re.match(r"^(?:local)?rule (\w+):$", line)
        if match:
            current = []
            jobs.setdefault(match.group(1), []).append(current)
        elif current is not None and line.startswith("    "):
            current.append(line.strip())
        else:
            current = None
    return jobs


def assert_dry_run_ok(result: subprocess.CompletedProcess, extra_rules: set[str] = frozenset()) -> None:
    output = result.stdout + result.stderr
    assert result.returncode == 0, output[-4000:]
    assert "This was a dry-run" in output
    jobs = scheduled_jobs(output)
    assert CORE_RULES | extra_rules <= set(jobs), sorted(CORE_RULES - set(jobs))
    for rule, details in jobs.items():
        if rule in TARGET_RULES:
            continue
        for job in details:
            assert any(d.startswith("log: ") for d in job), (rule, job)
            assert any(d.startswith("benchmark: ") and d.endswith(".tsv") for d in job), (rule, job)
            resources = next(d for d in job if d.startswith("resources: "))
            assert "mem_mb=" in resources and "runtime=" in resources, (rule, resources)


def test_dry_run_default_config(workflow: Path) -> None:
    result = snakemake(workflow, "-n")
    assert_dry_run_ok(result)
    assert "synth" not in scheduled_jobs(result.stdout + result.stderr)
    assert not (workflow / "data" / "processed").exists()  # a dry-run writes no outputs


def test_command_line_seeds(workflow: Path) -> None:
    """`--config seeds=[...]` (Snakemake hands nested command-line values over as strings) runs one
    training job per seed; a seed that is not a whole number is still refused by the schema."""
    result = snakemake(workflow, "-n", "--config", "seeds=[0,1,2,3]")
    assert_dry_run_ok(result)
    jobs = scheduled_jobs(result.stdout + result.stderr)
    assert len(jobs["dagger"]) == len(jobs["dqn_cold"]) == 4
    bad = snakemake(workflow, "-n", "--config", "seeds=[0,x]")
    assert bad.returncode == 2 and bad.stderr.splitlines() == ['config error: pipeline config: seeds[1]: expected an '
                                                               'integer, got "x"']


def test_dry_run_paper_config(workflow: Path) -> None:
    assert_dry_run_ok(snakemake(workflow, "-n", "--configfile", "pipelines/config/paper.yaml"), {"synth"})


@pytest.mark.skipif(importlib.util.find_spec("snakemake_executor_plugin_slurm") is None,
                    reason="snakemake-executor-plugin-slurm is not installed")
@pytest.mark.parametrize("config", [[], ["--configfile", "pipelines/config/paper.yaml"]], ids=["default", "paper"])
def test_dry_run_slurm_profile(workflow: Path, config: list[str]) -> None:
    """The profile's default resources reach every job and its per-rule overrides apply."""
    result = snakemake(workflow, "--profile", "pipelines/profiles/slurm", "-n", *config)
    assert_dry_run_ok(result, {"synth"} if config else set())
    jobs = scheduled_jobs(result.stdout + result.stderr)
    for rule, details in jobs.items():
        for job in details if rule not in TARGET_RULES else ():
            assert "cpus_per_task=1" in next(d for d in job if d.startswith("resources: ")), rule
    train_da = next(d for d in jobs["train_da"][0] if d.startswith("resources: "))
    assert "mem_mb=8000" in train_da and "runtime=60" in train_da


def test_lint_is_clean(workflow: Path) -> None:
    result = snakemake(workflow, "--lint")
    output = result.stdout + result.stderr
    assert result.returncode == 0 and "Lints for" not in output, output


def test_every_rule_declares_threads(workflow: Path) -> None:
    """Threads do not show in a dry-run when they are 1, so they are checked in the rule files."""
    sources = [workflow / "Snakefile", *sorted((workflow / "pipelines" / "rules").glob("*.smk"))]
    rules: dict[str, str] = {}
    for path in sources:
        parts = re.split(r"^[ \t]*(?:local)?rule (\w+):[ \t]*$", path.read_text(encoding="utf-8"), flags=re.M)
        rules.update(zip(parts[1::2], parts[2::2]))
    assert CORE_RULES | {"synth"} <= set(rules)
    missing = [name for name, body in rules.items()
               if name not in TARGET_RULES and not re.search(r"^[ \t]+threads:", body, flags=re.M)]
    assert missing == []
