"""`corpus-tools stage-config`: the workflow's per-stage config writer (a shell job, not a `run:` block)."""

from __future__ import annotations

import json
from pathlib import Path

import yaml

from corpus_tools.cli import main
from corpus_tools.core.config import load_corpus_config


def test_writes_the_sections_without_nulls(tmp_path: Path) -> None:
    sections = {"inventory": None, "tiers": {"utt": "{speaker}-words"}, "dqn": {"episodes": 7}, "split": None}
    out, log = tmp_path / "config" / "dqn.yaml", tmp_path / "stage_config_dqn.log"
    assert main(["stage-config", "--sections", json.dumps(sections), "--out", str(out), "--log", str(log)]) == 0
    assert yaml.safe_load(out.read_text(encoding="utf-8")) == {"tiers": {"utt": "{speaker}-words"},
                                                               "dqn": {"episodes": 7}}
    assert load_corpus_config(out).tiers.name("utt", "ELD") == "ELD-words"
    assert log.read_text(encoding="utf-8") == "stage config dqn.yaml: sections ['dqn', 'tiers']\n"


def test_bad_sections_exit_2(tmp_path: Path, capsys) -> None:
    out = tmp_path / "x.yaml"
    for bad, reason in (("{not json", "not JSON"), ("[1, 2]", "JSON object"),
                        (json.dumps({"inventory": {"types": "cup"}}), "x.yaml")):
        assert main(["stage-config", "--sections", bad, "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and reason in err[0], err
    assert not out.exists()
