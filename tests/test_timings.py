"""`corpus-tools timings`: Snakemake benchmark files -> per-job table, per-rule sums, bar plot."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from corpus_tools.cli import main
from corpus_tools.evaluation.timings import per_rule, read_benchmarks, rule_of

HEADER = "s\th:m:s\tmax_rss\tmax_vms\tmax_uss\tmax_pss\tio_in\tio_out\tmean_load\tcpu_time\n"


def bench(folder: Path, job: str, seconds: float, rss: str = "150.5", cpu: str = "1.25", runs: int = 1) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    rows = "".join(f"{seconds + i}\t0:00:01\t{rss}\t900\t80\t90\t0.1\t0.2\t50.0\t{cpu}\n" for i in range(runs))
    (folder / f"{job}.tsv").write_text(HEADER + rows, encoding="utf-8")


@pytest.mark.parametrize("job, rule", [("parse", "parse"), ("dagger_s0", "dagger"), ("dqn_paper_s12", "dqn"),
                                       ("dqn_cold_s1", "dqn_cold"), ("stage_config_train_da", "stage_config"),
                                       ("record_expert", "record_expert"), ("train_da", "train_da")])
def test_rule_of_job_names(job: str, rule: str) -> None:
    assert rule_of(job) == rule


def test_table_sums_per_rule_and_reads_the_last_run(tmp_path: Path) -> None:
    folder = tmp_path / "benchmarks"
    bench(folder, "parse", 2.0)
    bench(folder, "dagger_s0", 10.0, rss="300")
    bench(folder, "dagger_s1", 12.0, rss="320")
    bench(folder, "stage_config_split", 0.5, rss="NA", cpu="NA")
    bench(folder, "train_da", 30.0, runs=3)  # --benchmark-repeats: the last line is the latest run
    frame = read_benchmarks(folder)
    assert list(frame["job"]) == ["train_da", "dagger_s1", "dagger_s0", "parse", "stage_config_split"]
    assert frame.loc[0, "seconds"] == 32.0
    assert pd.isna(frame.set_index("job").loc["stage_config_split", "max_rss_mb"])
    rules = per_rule(frame).set_index("rule")
    assert rules.loc["dagger", "seconds"] == 22.0 and rules.loc["dagger", "jobs"] == 2
    assert rules.loc["dagger", "max_rss_mb"] == 320.0
    assert list(rules.index) == ["train_da", "dagger", "parse", "stage_config"]


def test_cli_writes_table_markdown_and_plot(tmp_path: Path) -> None:
    folder = tmp_path / "benchmarks"
    bench(folder, "parse", 2.0)
    bench(folder, "evaluate", 40.0, rss="812.4")
    assert main(["timings", str(folder), "--out", str(tmp_path / "out")]) == 0
    md = (tmp_path / "out" / "timings.md").read_text(encoding="utf-8")
    assert "| evaluate | 1 | 40.0 | 1.2 | 812 |" in md and "2 jobs, 42.0 s" in md
    csv = pd.read_csv(tmp_path / "out" / "timings.csv")
    assert list(csv["job"]) == ["evaluate", "parse"]
    assert (tmp_path / "out" / "timings.png").read_bytes().startswith(b"\x89PNG")


@pytest.mark.parametrize("content, reason", [("", "header"), ("s\tmax_rss\n", "header"),
                                             ("s\tmax_rss\nfast\t10\n", "not a number"),
                                             ("s\tmax_rss\n-1\t10\n", "non-negative"),
                                             ("max_rss\n10\n", "'s' column")])
def test_bad_benchmark_file_is_one_error_line(tmp_path: Path, capsys, content: str, reason: str) -> None:
    folder = tmp_path / "benchmarks"
    folder.mkdir()
    (folder / "parse.tsv").write_text(content, encoding="utf-8")
    assert main(["timings", str(folder), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "parse.tsv" in err[0] and reason in err[0], err
    assert not (tmp_path / "out").exists()


def test_empty_folder_refused(tmp_path: Path, capsys) -> None:
    (tmp_path / "benchmarks").mkdir()
    assert main(["timings", str(tmp_path / "benchmarks"), "--out", str(tmp_path / "out")]) == 2
    assert "no benchmark" in capsys.readouterr().err
