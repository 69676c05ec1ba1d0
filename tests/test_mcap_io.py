"""MCAP trajectory I/O: round trip with CRC and schema validation, metadata, truncation recovery,
interrupted writers, and corpus-session conversion."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message, Schema
from mcap.stream_reader import breakup_chunk

from corpus_tools import __version__
from corpus_tools.core.errors import InputError
from corpus_tools.core.mcap_io import (
    INTENT_FIELDS,
    NS_PER_S,
    TOPIC_SCHEMAS,
    EpisodeLogger,
    JsonDecoderFactory,
    MessageDecodeError,
    TrajectoryWriter,
    TruncatedMcapError,
    corpus_sessions_to_mcap,
    iter_messages_recover,
    read_mcap,
    read_metadata,
)
from corpus_tools.core.spec import ACTION_NAMES, N_ACTIONS, Var
from corpus_tools.core.tables import MARKER

META = {"corpus": "fixture", "config_hash": "c0ffee", "seed": 7, "run": "test"}
GOALS = [{"object": "red-cup", "type": "cup", "attribute": "red", "location": "drawer"},
         {"object": "blue-ball", "type": "ball", "attribute": "blue", "location": "shelf"}]


class RecordingWriter(TrajectoryWriter):
    """Keeps a JSON copy of everything logged, to compare the file against."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.logged: list[tuple[int, str, Any]] = []

    def log(self, topic: str, obj: Any, log_time_ns: int) -> None:
        self.logged.append((log_time_ns, topic, json.loads(json.dumps(obj))))
        super().log(topic, obj, log_time_ns)


def log_episodes(writer: TrajectoryWriter, n_episodes: int, seed: int = 0, turns: int = 5) -> EpisodeLogger:
    """Random but seeded episodes through EpisodeLogger (simulated 1.5 s per move)."""
    rng = np.random.default_rng(seed)
    logger = EpisodeLogger(writer)
    for ep in range(n_episodes):
        goal = GOALS[ep % 2]
        logger.begin_episode(ep, seed + ep, goal)
        for turn in range(turns):
            clean = {"da": "instruct", "type": goal["type"], "location": goal["location"] if turn else None}
            perceived = dict(clean, type="ball" if rng.random() < 0.3 else goal["type"])
            state = {v: Var(int(rng.integers(3))) for v in ("O_T", "L", "O")}
            state["clean"] = {v: (Var.MATCH if state[v] == Var.MISMATCH and rng.random() < 0.5 else state[v])
                              for v in ("O_T", "L", "O")}
            action = int(rng.integers(N_ACTIONS))
            eld_text = None if turn == 2 else f"I want the {goal['attribute']} {goal['type']} ({turn})"
            logger.step(None, eld_text, clean, perceived, {"id": action, "target": goal["location"]},
                        "okay" if action == 8 else None, state, -1.0, action == 2)
        logger.end_episode(None, success=ep % 3 != 1)
    return logger


def test_round_trip_every_message_decoded_and_equal(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with RecordingWriter(path, META) as writer:
        log_episodes(writer, n_episodes=4)
    df = read_mcap(path, validate_crcs=True, validate_schema=True)
    assert len(df) == len(writer.logged) > 100
    assert list(zip(df.log_time_ns, df.topic, df.message)) == writer.logged
    assert set(df.topic) == set(TOPIC_SCHEMAS)
    assert df["schema"][df.topic == "/eld/utterance"].eq("foxglove.Log").all()
    assert df["episode"].notna().all() and df["episode"].is_monotonic_increasing
    assert sorted(df["episode"].unique()) == [0, 1, 2, 3]
    assert df.log_time_ns.is_monotonic_increasing
    assert set(df.speaker.dropna()) == {"ELD", "HEL"}
    assert df.text[df.topic == "/eld/utterance"].str.startswith("I want").all()
    # recovery on a complete file yields everything, in file order, without error
    assert [(m.log_time_ns, m.topic, m.message) for m in iter_messages_recover(path)] == writer.logged
    assert not list(tmp_path.glob(".*"))  # no temp file left


def test_episode_logger_timing_and_messages(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with TrajectoryWriter(path, META) as writer:
        logger = log_episodes(writer, n_episodes=2, turns=3)
    df = read_mcap(path)
    ends = [m for t, m in zip(df.topic, df.message) if t == "/episode" and m["event"] == "end"]
    assert [(e["turns"], e["moves"], e["total_reward"], e["success"]) for e in ends] == [
        (3, 6, -3.0, True), (3, 6, -3.0, False)]
    eld = df[df.topic == "/eld/intent"].log_time_ns.tolist()
    hel = df[df.topic == "/hel/action"].log_time_ns.tolist()
    move = 3 * NS_PER_S // 2
    assert eld[:3] == [0, 2 * move, 4 * move] and hel[:3] == [move, 3 * move, 5 * move]
    assert logger.now_ns == 12 * move  # 2 episodes x 3 turns x 2 moves
    actions = [m for t, m in zip(df.topic, df.message) if t == "/hel/action"]
    assert all(a["name"] == ACTION_NAMES[a["id"]] for a in actions)
    perceived = [m for t, m in zip(df.topic, df.message) if t == "/eld/perceived"]
    assert all(set(p["corrupted"]) == set(INTENT_FIELDS) for p in perceived)
    assert any(p["corrupted"]["type"] for p in perceived) and not all(p["corrupted"]["type"] for p in perceived)
    states = [m for t, m in zip(df.topic, df.message) if t == "/im/state"]
    assert all(s["injected"] == [v for v in ("O_T", "L", "O") if s[v] != s["clean"][v]] for s in states)
    # turn 2 is silent: no /eld/utterance message, the intent is still there
    assert (df.topic == "/eld/utterance").sum() == (df.topic == "/eld/intent").sum() - 2


def test_metadata_present(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with TrajectoryWriter(path, META) as writer:
        writer.log("/reward", {"value": -1.0, "illegal": False}, 5)
    meta = read_metadata(path)
    assert meta["corpus"] == "fixture" and meta["config_hash"] == "c0ffee" and meta["seed"] == "7"
    assert meta["run"] == "test" and meta["package_version"] == __version__
    assert meta["complete"] == "true" and meta["messages"] == "1"


def test_foxglove_log_schema(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with TrajectoryWriter(path, META) as writer:
        log_episodes(writer, n_episodes=1, turns=2)
    with open(path, "rb") as fh:
        summary = make_reader(fh, validate_crcs=True).get_summary()
    by_topic = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    assert {c.message_encoding for c in summary.channels.values()} == {"json"}
    log_schema = by_topic["/eld/utterance"]
    assert log_schema.name == "foxglove.Log" and log_schema.encoding == "jsonschema"
    assert by_topic["/hel/utterance"].id == log_schema.id  # one schema shared by both Log topics
    props = json.loads(log_schema.data)["properties"]
    assert set(props) == {"timestamp", "level", "message", "name", "file", "line"}
    assert set(props["timestamp"]["properties"]) == {"sec", "nsec"}
    assert {"title": "INFO", "const": 2} in props["level"]["oneOf"]
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    df = read_mcap(path)
    logs = df[df.schema == "foxglove.Log"]
    for t, m in zip(logs.log_time_ns, logs.message):
        assert m["level"] == 2 and m["timestamp"]["sec"] * NS_PER_S + m["timestamp"]["nsec"] == t
        assert m["name"] in ("ELD", "HEL") and m["file"] == "episode-0"


def _complete_chunk_messages(path: Path, cut: int) -> int:
    """Messages in the chunks that lie wholly before byte `cut` of a finished file."""
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
        n = 0
        for index in summary.chunk_indexes:
            if index.chunk_start_offset + index.chunk_length <= cut:
                fh.seek(index.chunk_start_offset + 1 + 8)
                chunk = Chunk.read(ReadDataStream(fh))
                n += sum(isinstance(r, Message) for r in breakup_chunk(chunk, validate_crc=True))
    return n


@pytest.mark.parametrize("fraction", [0.6, 0.25])
def test_truncated_file_recovers_complete_chunks(tmp_path: Path, fraction: float) -> None:
    path = tmp_path / "run.mcap"
    with RecordingWriter(path, META, chunk_size=4096) as writer:
        log_episodes(writer, n_episodes=8)
    data = path.read_bytes()
    cut = int(len(data) * fraction)
    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(data[:cut])
    expected = _complete_chunk_messages(path, cut)
    assert 0 < expected < len(writer.logged)
    recovered = []
    with pytest.raises(TruncatedMcapError) as info:
        for msg in iter_messages_recover(truncated):
            recovered.append((msg.log_time_ns, msg.topic, msg.message))
    assert recovered == writer.logged[:expected]
    assert info.value.recovered == expected
    assert str(truncated) in str(info.value) and f"{expected} messages" in str(info.value)
    with pytest.raises(InputError, match="truncated or unfinished"):
        read_mcap(truncated)


def test_keyboard_interrupt_leaves_finished_readable_file(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with pytest.raises(KeyboardInterrupt):
        with RecordingWriter(path, META, chunk_size=2048) as writer:
            log_episodes(writer, n_episodes=3)
            raise KeyboardInterrupt
    df = read_mcap(path, validate_crcs=True, validate_schema=True)
    assert list(zip(df.log_time_ns, df.topic, df.message)) == writer.logged
    meta = read_metadata(path)
    assert meta["complete"] == "false" and meta["end_reason"] == "KeyboardInterrupt"
    assert meta["messages"] == str(len(writer.logged))
    assert [p.name for p in tmp_path.iterdir()] == ["run.mcap"]


def test_failure_while_finishing_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def full_disk(fd: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("corpus_tools.core.mcap_io.os.fsync", full_disk)
    with pytest.raises(InputError, match="run.mcap: cannot write .No space left on device"):
        with TrajectoryWriter(tmp_path / "run.mcap", META) as writer:
            writer.log("/reward", {"value": 1.0, "illegal": False}, 0)
    assert list(tmp_path.iterdir()) == []


def test_writer_rejects_bad_use(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="seed"):
        TrajectoryWriter(tmp_path / "x.mcap", {"corpus": "c", "config_hash": "h"})
    with pytest.raises(ValueError, match="unknown topic"):
        with TrajectoryWriter(tmp_path / "x.mcap", META) as writer:
            writer.log("/nope", {}, 0)
    with pytest.raises(ValueError):  # NaN is not JSON
        with TrajectoryWriter(tmp_path / "y.mcap", META) as writer:
            writer.log("/reward", {"value": float("nan"), "illegal": False}, 0)


def test_decoder_checks_required_keys() -> None:
    schema = TOPIC_SCHEMAS["/reward"]
    record = Schema(id=1, name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode())
    decode = JsonDecoderFactory().decoder_for("json", record)
    assert decode(b'{"value":-1.0,"illegal":true}') == {"value": -1.0, "illegal": True}
    with pytest.raises(MessageDecodeError, match="illegal"):
        decode(b'{"value":-1.0}')
    with pytest.raises(MessageDecodeError, match="invalid JSON"):
        decode(b"{nope")
    strict = JsonDecoderFactory(validate=True).decoder_for("json", record)
    with pytest.raises(MessageDecodeError):
        strict(b'{"value":"high","illegal":true}')
    assert JsonDecoderFactory().decoder_for("cdr", record) is None


def test_corrupted_chunk_fails_crc_validation(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with TrajectoryWriter(path, META) as writer:
        log_episodes(writer, n_episodes=2)
    with open(path, "rb") as fh:
        index = make_reader(fh).get_summary().chunk_indexes[0]
    data = bytearray(path.read_bytes())
    pos = index.chunk_start_offset + index.chunk_length - 20  # inside the compressed payload
    data[pos] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(InputError, match="damaged") as info:
        read_mcap(path, validate_crcs=True)
    assert str(path) in str(info.value)


def test_missing_file_is_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not found"):
        read_mcap(tmp_path / "absent.mcap")


# --------------------------------------------------------------------------- corpus sessions

def corpus_frames() -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """A hand-made session s1 with two tasks (7 moves) and an empty session s2."""
    cols = ["session_id", "task_id", "move_idx", "speaker", "start_s", "end_s", "text", "da", "point_target",
            "ho_action", "ho_target", "ref_type", "ref_attribute", "ref_location", "ref_object"]
    rows = [
        ("s1", 0, 0, "ELD", 1.25, 2.0, "I need the red cup", "instruct", None, None, None, "cup", "red", None, None),
        ("s1", 0, 1, "HEL", 2.5, 3.0, "where is it?", "query-w", None, None, None, None, None, None, None),
        ("s1", 0, 2, "ELD", 3.2, 4.0, "in there", "reply-w", "drawer", None, None, None, None, "drawer", None),
        ("s1", 0, 3, "HEL", 4.5, 6.0, None, None, None, "open", "drawer", None, None, None, None),
        ("s1", 0, 4, "HEL", 6.5, 7.5, "this one?", "query-yn", None, "show", "red-cup", None, None, None, None),
        ("s1", 1, 0, "ELD", 10.0, 11.0, "now a ball", "instruct", None, None, None, "ball", None, None, None),
        ("s1", 1, 1, "HEL", 11.5, 12.0, "on the shelf?", "check", "shelf", None, None, None, None, "shelf", None),
    ]
    moves = pd.DataFrame(rows, columns=cols)
    tasks = pd.DataFrame({
        "session_id": ["s1", "s1"], "task_id": [0, 1], "start_s": [1.0, 9.5], "end_s": [8.0, 13.0],
        "target_object": ["red-cup", "blue-ball"], "target_type": ["cup", "ball"],
        "target_attribute": ["red", "blue"], "target_location": ["drawer", "shelf"],
        "success": [True, False], "n_moves": [5, 2]})
    sessions = pd.DataFrame({"session_id": ["s1", "s2"], "source_file": ["s1.eaf", "s2.eaf"],
                             "source_sha256": ["ab" * 32, "cd" * 32], "n_tasks": [2, 0], "duration_s": [13.5, 1.0]})
    return moves, tasks, sessions


def test_corpus_sessions_to_mcap(tmp_path: Path) -> None:
    moves, tasks, sessions = corpus_frames()
    out = tmp_path / "mcap"
    paths = corpus_sessions_to_mcap(moves, tasks, sessions, out, "fixture")
    assert paths == [out / "s1.mcap", out / "s2.mcap"]
    df = read_mcap(out / "s1.mcap", validate_schema=True)
    assert df.topic.value_counts().to_dict() == {
        "/eld/utterance": 3, "/hel/utterance": 3, "/eld/intent": 3, "/hel/action": 4, "/episode": 4}
    assert df[df.topic == "/eld/intent"].log_time_ns.tolist() == [1_250_000_000, 3_200_000_000, 10 * NS_PER_S]
    assert df[df.topic == "/episode"].log_time_ns.tolist() == [NS_PER_S, 8 * NS_PER_S, 9_500_000_000, 13 * NS_PER_S]
    assert df[df.topic == "/eld/utterance"].text.tolist() == ["I need the red cup", "in there", "now a ball"]
    actions = [m for t, m in zip(df.topic, df.message) if t == "/hel/action"]
    assert [(a["da"], a["physical"], a["target"]) for a in actions] == [
        ("query-w", None, None), (None, "open", "drawer"), ("query-yn", "show", "red-cup"),
        ("check", "point", "shelf")]
    intents = [m for t, m in zip(df.topic, df.message) if t == "/eld/intent"]
    assert intents[1] == {"da": "reply-w", "type": None, "attribute": None, "location": "drawer", "object": None,
                          "point_target": "drawer", "ho_action": None}
    ends = [m for t, m in zip(df.topic, df.message) if t == "/episode" and m["event"] == "end"]
    assert [(e["episode"], e["success"], e["moves"], e["turns"], e["goal"]["object"]) for e in ends] == [
        (0, True, 5, 2, "red-cup"), (1, False, 2, 1, "blue-ball")]
    assert df.episode.tolist() == [0] * 11 + [1] * 6
    meta = read_metadata(out / "s1.mcap")
    assert meta["corpus"] == "fixture" and meta["session_id"] == "s1" and meta["source_sha256"] == "ab" * 32
    assert len(read_mcap(out / "s2.mcap")) == 0 and read_metadata(out / "s2.mcap")["complete"] == "true"
    # rerun replaces the folder as a whole; nothing else is left next to it
    corpus_sessions_to_mcap(moves[moves.task_id == 0], tasks[tasks.task_id == 0], sessions[:1], out, "fixture")
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "s1.mcap"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mcap"]


def test_corpus_conversion_refuses_bad_input(tmp_path: Path) -> None:
    moves, tasks, sessions = corpus_frames()
    with pytest.raises(InputError, match="lacks sessions"):
        corpus_sessions_to_mcap(moves, tasks, sessions[sessions.session_id == "s2"], tmp_path / "a", "fixture")
    with pytest.raises(InputError, match="missing tasks"):
        corpus_sessions_to_mcap(moves, tasks[tasks.task_id == 0], sessions, tmp_path / "b", "fixture")
    with pytest.raises(InputError, match="lacks columns"):
        corpus_sessions_to_mcap(moves.drop(columns=["da"]), tasks, sessions, tmp_path / "c", "fixture")
    other = tmp_path / "processed"
    other.mkdir()
    (other / "moves.parquet").write_bytes(b"keep me")
    with pytest.raises(InputError, match="refusing"):
        corpus_sessions_to_mcap(moves, tasks, sessions, other, "fixture")
    assert (other / "moves.parquet").read_bytes() == b"keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["processed"]
