"""record: simulated episodes and parsed corpus sessions to MCAP; the noise probe and the clean state."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from corpus_tools.cli import main
from corpus_tools.core.config import CorpusConfig, Inventory, config_hash
from corpus_tools.core.mcap_io import read_mcap, read_metadata
from corpus_tools.core.spec import Intent, IntentCodec
from corpus_tools.corpus.parse import parse_corpus, write_tables
from corpus_tools.dialogue.eld_text import template_utterance
from corpus_tools.env.find_task import EnvConfig
from corpus_tools.env.noise import (
    NOISE_PRESETS,
    NoisyPerception,
    PerceptionNoise,
    with_noise,
)
from corpus_tools.evaluation.record import record_episodes
from corpus_tools.policy.policies import RulePolicy

FIXTURE_RAW = Path(__file__).resolve().parents[1] / "data" / "raw" / "fixture"
INV = Inventory()
TOPICS = {"/eld/utterance", "/eld/intent", "/eld/perceived", "/hel/action", "/hel/utterance", "/im/state",
          "/reward", "/episode"}


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("record") / "rule.mcap"
    assert main(["record", "--policy", "rule", "--out", str(out), "--episodes", "6", "--seed", "3",
                 "--noise", "user-study", "--corpus-name", "test-corpus"]) == 0
    return out


def test_recording_reads_back_with_crcs_and_schemas(recording: Path) -> None:
    df = read_mcap(recording, validate_crcs=True, validate_schema=True)
    assert set(df["topic"]) == TOPICS
    events = [m for m in df.loc[df["topic"] == "/episode", "message"]]
    starts = [e for e in events if e["event"] == "start"]
    ends = [e for e in events if e["event"] == "end"]
    assert [e["episode"] for e in starts] == [e["episode"] for e in ends] == list(range(6))
    assert [e["seed"] for e in starts] == [3 + i for i in range(6)]
    # one /hel/action, /im/state and /reward per turn; the episode ends count the turns
    n_turns = sum(e["turns"] for e in ends)
    for topic in ("/hel/action", "/im/state", "/reward", "/eld/intent", "/eld/perceived"):
        assert (df["topic"] == topic).sum() == n_turns
    rewards = df.loc[df["topic"] == "/reward", "message"].map(lambda m: m["value"])
    assert sum(e["total_reward"] for e in ends) == pytest.approx(rewards.sum())
    assert all(e["success"] for e in ends)  # the rule policy solves these episodes
    assert df["log_time_ns"].is_monotonic_increasing


def test_recording_metadata(recording: Path) -> None:
    meta = read_metadata(recording)
    assert meta["corpus"] == "test-corpus" and meta["seed"] == "3" and meta["complete"] == "true"
    assert len(meta["config_hash"]) == 64 and meta["package_version"] and meta["noise"] == "user-study"


def test_injected_state_only_where_perception_erred(recording: Path) -> None:
    df = read_mcap(recording)
    perceived = df.loc[df["topic"] == "/eld/perceived", "message"].tolist()
    states = df.loc[df["topic"] == "/im/state", "message"].tolist()
    assert any(p["noise"] for p in perceived)  # the user-study rates corrupt some acts
    for p, s in zip(perceived, states, strict=True):
        if s["injected"]:
            assert p["noise"] and any(p["corrupted"].values())
        if not any(p["corrupted"].values()):
            assert not s["injected"]


def test_recording_is_deterministic(tmp_path: Path) -> None:
    cfg = with_noise(EnvConfig(), "user-study")
    paths = []
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        path = tmp_path / f"{name}.mcap"
        record_episodes(RulePolicy(), path, episodes=3, seed=seed, corpus="x", env_config=cfg)
        paths.append(path)
    a, b, c = (read_mcap(p)["message"].tolist() for p in paths)
    assert a == b and a != c
    assert read_metadata(paths[0])["config_hash"] == read_metadata(paths[1])["config_hash"]
    assert read_metadata(paths[0])["config_hash"] != read_metadata(paths[2])["config_hash"]


def test_noisy_perception_reports_the_kinds_it_injects() -> None:
    codec = IntentCodec(INV)
    intents = [Intent(da="instruct", type="cup", attribute="red", object="red-cup"), Intent(da="reply-y"),
               Intent(point_target="shelf"), Intent()]
    codes = codec.encode_many(intents)
    rng = np.random.default_rng(0)
    always_ssre = NoisyPerception(PerceptionNoise(INV, ssre=1.0, wrong_da=1.0, wrong_point=0.0))
    out = always_ssre.batch(codes, rng)
    ssre, wrong_da, wrong_point = always_ssre.last_flags
    assert ssre.tolist() == [True, True, False, False] and not wrong_da.any() and not wrong_point.any()
    assert (out.da[:2] != codes.da[:2]).all() and out.point[2] == codes.point[2]
    assert always_ssre.tally.rates()["ssre_rate"] == 1.0
    pointing = NoisyPerception(PerceptionNoise(INV, ssre=0.0, wrong_da=0.0, wrong_point=1.0))
    perceived = pointing.single(Intent(point_target="shelf"), rng)
    assert pointing.last_kinds == ("wrong_pointing",) and perceived.point_target in ("drawer", "cabinet")
    assert pointing.tally.rates()["wrong_point_rate"] == 1.0


def test_noise_presets_are_the_user_study_rates() -> None:
    assert NOISE_PRESETS["user-study"] == (0.064, 0.151, 0.136)
    assert with_noise(EnvConfig(), "none").ssre == 0.0
    assert config_hash({"a": 1, "b": [2]}) == config_hash({"b": [2], "a": 1}) != config_hash({"a": 2, "b": [2]})


def test_template_utterances_carry_the_slots() -> None:
    assert template_utterance(Intent(), INV) is None
    text = template_utterance(Intent(da="instruct", type="cup", attribute="red", location="drawer"), INV)
    assert "red cup" in text and "drawer" in text
    assert template_utterance(Intent(da="reply-n"), INV) == "No."
    assert "that one" in template_utterance(Intent(da="clarify", point_target="red-cup"), INV)


@pytest.fixture(scope="module")
def tables_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("parsed") / "tables"
    write_tables(parse_corpus(FIXTURE_RAW, CorpusConfig()), out)
    return out


def test_record_with_corpus_utterances(tables_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "words.mcap"
    assert main(["record", "--policy", "rule", "--tables", str(tables_dir), "--out", str(out), "--episodes", "4",
                 "--noise", "none"]) == 0
    assert read_metadata(out)["eld_words"] == "corpus:tables:test" and read_metadata(out)["corpus"] == "tables"
    df = read_mcap(out)
    intents = df[df["topic"] == "/eld/intent"].set_index("log_time_ns")["message"]
    said = df[df["topic"] == "/eld/utterance"]
    assert len(said) > 5
    # each utterance belongs to its turn's intent, and the words are the corpus's, not the templates'
    templated = [template_utterance(Intent(**intents[t]), INV) for t in said["log_time_ns"]]
    assert all(intents[t]["da"] is not None for t in said["log_time_ns"])
    assert np.mean([a != b for a, b in zip(said["text"], templated, strict=True)]) > 0.5


def test_record_corpus_sessions_with_real_timing(tables_dir: Path, tmp_path: Path) -> None:
    tables = {name: pd.read_parquet(tables_dir / f"{name}.parquet") for name in ("sessions", "tasks")}
    out = tmp_path / "sessions"
    assert main(["record", "--corpus", str(tables_dir), "--out", str(out)]) == 0
    files = sorted(out.glob("*.mcap"))
    assert len(files) == len(tables["sessions"])
    first = tables["sessions"]["session_id"].iloc[0]
    df = read_mcap(out / f"{first}.mcap")
    tasks = tables["tasks"][tables["tasks"]["session_id"] == first].sort_values("start_s")
    episodes = df[df["topic"] == "/episode"]
    starts = episodes[episodes["message"].map(lambda m: m["event"] == "start")]
    assert len(starts) == len(tasks)
    assert starts["log_time_ns"].iloc[0] == round(tasks["start_s"].iloc[0] * 1e9)
    assert read_metadata(out / f"{first}.mcap")["corpus"] == "tables"


def test_bad_output_is_refused_without_leftovers(tmp_path: Path, capsys) -> None:
    assert main(["record", "--policy", "rule", "--out", str(tmp_path / "x.txt"), "--episodes", "2"]) == 2
    assert "x.txt" in capsys.readouterr().err
    assert main(["record", "--policy", "nonsense", "--out", str(tmp_path / "y.mcap")]) == 2
    assert list(tmp_path.iterdir()) == []
