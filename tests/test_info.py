"""`corpus-tools info`: Parquet and MCAP summaries, JSON output, exit status 2 on bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from corpus_tools.cli import main
from corpus_tools.core.mcap_io import EpisodeLogger, TrajectoryWriter
from corpus_tools.core.tables import write_df
from corpus_tools.evaluation.info import summarize


def moves_table(path: Path) -> pd.DataFrame:
    n = 40
    df = pd.DataFrame({
        "session_id": ["s1"] * 25 + ["s2"] * 15, "task_id": [i // 10 for i in range(n)],
        "move_idx": [i % 10 for i in range(n)], "speaker": ["ELD", "HEL"] * 20,
        "start_s": [float(i) for i in range(n)], "end_s": [i + 0.5 for i in range(n)],
        "text": [f"utterance {i}" if i % 4 else None for i in range(n)],  # 30 distinct values, 10 nulls
        "da": ["instruct", "query-w", "reply-w", "acknowledge"] * 10,
        "point_target": [None] * 38 + ["drawer", "shelf"],
        "ho_action": [None] * n, "ho_target": [None] * n, "ref_type": ["cup" if i % 5 == 0 else None for i in range(n)],
        "ref_attribute": [None] * n, "ref_location": [None] * n, "ref_object": [None] * n})
    for slot in ("type", "attribute", "location", "object"):   # the intent level: here all explicit
        df[f"intent_{slot}"] = df[f"ref_{slot}"]
    write_df(df, "moves", path)
    return df


def trajectory(path: Path, successes: list[bool], truncate: float | None = None) -> None:
    with TrajectoryWriter(path, {"corpus": "fixture", "config_hash": "abc123", "seed": 3},
                          chunk_size=1024) as writer:
        logger = EpisodeLogger(writer)
        for ep, success in enumerate(successes):
            logger.begin_episode(ep, 100 + ep, {"object": "red-cup", "type": "cup", "attribute": "red",
                                                "location": "drawer"})
            for _ in range(ep + 1):
                logger.step(None, "the red cup", {"da": "instruct", "type": "cup"}, {"da": "instruct", "type": "cup"},
                            {"id": 0}, "where is it?", {"O_T": 1, "L": 0, "O": 0}, -1.0, False)
            logger.end_episode(None, success)
    if truncate is not None:
        data = path.read_bytes()
        path.write_bytes(data[: int(len(data) * truncate)])


def test_parquet_summary(tmp_path: Path) -> None:
    path = tmp_path / "moves.parquet"
    moves_table(path)
    s = summarize(path)
    assert s["format"] == "parquet" and s["rows"] == 40
    assert s["table"] == "moves" and s["schema_version"] == "1"
    cols = {c["name"]: c for c in s["columns"]}
    assert cols["task_id"]["type"] == "int32" and cols["start_s"]["type"] == "double"
    assert cols["text"]["nulls"] == 10 and cols["ho_action"]["nulls"] == 40 and cols["speaker"]["nulls"] == 0
    vc = s["value_counts"]
    assert vc["speaker"] == {"ELD": 20, "HEL": 20}
    assert vc["session_id"] == {"s1": 25, "s2": 15} and list(vc["session_id"]) == ["s1", "s2"]
    assert vc["point_target"] == {"drawer": 1, "shelf": 1}
    assert vc["text"]["utterance 1"] == 1 and len(vc["text"]) == 30  # exactly at the limit
    assert "task_id" not in vc and "ho_action" not in vc  # not a string column / all null


def test_parquet_many_categories_and_foreign_table(tmp_path: Path) -> None:
    path = tmp_path / "other.parquet"
    pq.write_table(pa.table({"word": [f"w{i}" for i in range(31)], "n": list(range(31))}), path)
    s = summarize(path)
    assert s["table"] is None and s["schema_version"] is None
    assert s["value_counts"] == {}  # 31 distinct values: not categorical


def test_cli_parquet_text_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "moves.parquet"
    moves_table(path)
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "rows: 40" in out and "matches the moves table" in out and "schema version: 1" in out
    assert "speaker: ELD (20), HEL (20)" in out and "ho_action:" not in out.split("value counts")[1]
    assert main(["info", str(path), "--json"]) == 0
    parsed = json.loads(capsys.readouterr().out)
    assert parsed["rows"] == 40 and parsed["value_counts"]["da"]["instruct"] == 10


def test_mcap_summary(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "run.mcap"
    trajectory(path, [True, False, True, True])
    assert main(["info", str(path), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["format"] == "mcap"
    assert s["metadata"]["corpus"] == "fixture" and s["metadata"]["seed"] == "3"
    assert s["metadata"]["complete"] == "true"
    topics = {t["topic"]: t for t in s["topics"]}
    turns = 1 + 2 + 3 + 4
    assert topics["/eld/utterance"] == {"topic": "/eld/utterance", "schema": "foxglove.Log", "encoding": "json",
                                        "messages": turns}
    assert topics["/episode"]["messages"] == 8 and topics["/reward"]["messages"] == turns
    assert s["messages"] == sum(t["messages"] for t in s["topics"])
    assert s["episodes"] == 4 and s["episodes_ended"] == 4 and s["success_rate"] == pytest.approx(0.75)
    assert s["mean_turns"] == pytest.approx(2.5) and s["chunks"] > 1 and s["compression"] == ["zstd"]
    assert s["start_ns"] == 0 and s["duration_s"] == pytest.approx(turns * 2 * 1.5)
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "success rate 75.0 %" in out and "/eld/utterance" in out and "foxglove.Log" in out
    assert "time span: 0.000 s .. 30.000 s (30.000 s)" in out


@pytest.mark.parametrize("content", [b"", b"garbage, not a table\n", b"PAR1 broken parquet"])
def test_garbage_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes) -> None:
    path = tmp_path / "garbage.bin"
    path.write_bytes(content)
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and len(err.strip().splitlines()) == 1


def test_missing_path_and_truncated_mcap_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(tmp_path / "absent.parquet")]) == 2
    assert "not found" in capsys.readouterr().err
    assert main(["info", str(tmp_path)]) == 2
    assert "not a file" in capsys.readouterr().err
    path = tmp_path / "cut.mcap"
    trajectory(path, [True] * 6, truncate=0.5)
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err
    assert "truncated MCAP file" in err and "messages of complete chunks recovered" in err
