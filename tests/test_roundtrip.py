"""Generate -> write .eaf -> parse gives back the generator's ground truth, and pympi agrees with the parser.

Checked on the committed fixture (parsed in memory) and on a fresh corpus
written and parsed through the CLI (Parquet tables read back).
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from corpus_tools.cli import main
from corpus_tools.core.config import CorpusConfig, Inventory, TierNames
from corpus_tools.core.tables import read_df
from corpus_tools.corpus import reftier, synth
from corpus_tools.corpus.parse import parse_corpus

REPO = Path(__file__).resolve().parents[1]
FIXTURE = REPO / "data" / "raw" / "fixture"
INV = Inventory()
FRESH_SESSIONS, FRESH_SEED = 12, 99


def _none(value: Any) -> Any:
    """Missing cells (None, NaN, pd.NA) as None."""
    return None if value is None or value is pd.NA or (isinstance(value, float) and value != value) else value


def _rows(df: pd.DataFrame, cols: list[str]) -> list[tuple]:
    return [tuple(_none(v) for v in row) for row in df[cols].itertuples(index=False)]


@pytest.fixture(scope="module")
def fixture_case() -> tuple[list[synth.Session], dict[str, pd.DataFrame]]:
    truth = synth.generate_corpus(synth.PRESETS["fixture"], INV, synth.DEFAULT_SEED)
    return truth, parse_corpus(FIXTURE, CorpusConfig())


@pytest.fixture(scope="module")
def fresh_case(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[synth.Session], dict[str, pd.DataFrame]]:
    root = tmp_path_factory.mktemp("roundtrip")
    raw, processed = root / "raw", root / "processed"
    assert main(["synth", "--sessions", str(FRESH_SESSIONS), "--seed", str(FRESH_SEED), "--out", str(raw)]) == 0
    assert main(["parse", str(raw), "--out", str(processed)]) == 0
    tables = {name: read_df(processed / f"{name}.parquet", name)
              for name in ("sessions", "tasks", "moves", "da_examples")}
    truth = synth.generate_corpus(replace(synth.PRESETS["paper"], n_sessions=FRESH_SESSIONS), INV, FRESH_SEED)
    return truth, tables


@pytest.fixture(params=["fixture", "fresh"])
def case(request: pytest.FixtureRequest) -> tuple[list[synth.Session], dict[str, pd.DataFrame]]:
    return request.getfixturevalue(f"{request.param}_case")


def test_sessions_and_tasks_match(case: tuple[list[synth.Session], dict[str, pd.DataFrame]]) -> None:
    truth, tables = case
    assert _rows(tables["sessions"], ["session_id", "source_file", "n_tasks"]) == [
        (s.session_id, f"{s.session_id}.eaf", len(s.tasks)) for s in truth]
    cols = ["session_id", "task_id", "target_object", "target_type", "target_attribute", "target_location",
            "success", "n_moves", "start_s", "end_s"]
    assert _rows(tables["tasks"], cols) == [
        (s.session_id, t.task_id, t.target_object, t.target_type, t.target_attribute, t.target_location,
         t.success, len(t.moves), t.start_ms / 1000, t.end_ms / 1000) for s in truth for t in s.tasks]


def test_moves_per_speaker_per_task_match(case: tuple[list[synth.Session], dict[str, pd.DataFrame]]) -> None:
    truth, tables = case
    expected = Counter((s.session_id, t.task_id, m.speaker) for s in truth for t in s.tasks for m in t.moves)
    got = Counter(_rows(tables["moves"], ["session_id", "task_id", "speaker"]))
    assert got == expected
    assert {sp for _, _, sp in expected} == {"ELD", "HEL"}


def test_every_move_matches_in_order(case: tuple[list[synth.Session], dict[str, pd.DataFrame]]) -> None:
    """Timing, text, DA, gestures, actions and gold referents of each move, in the parser's order."""
    truth, tables = case
    cols = ["session_id", "task_id", "move_idx", "speaker", "start_s", "end_s", "text", "da", "point_target",
            "ho_action", "ho_target", "ref_type", "ref_attribute", "ref_location", "ref_object"]
    expected = [(s.session_id, t.task_id, i, m.speaker, m.start_ms / 1000, m.end_ms / 1000, m.text, m.da, m.point,
                 m.ho_action, m.ho_target, *(m.refs.get(k) for k in reftier.REF_KEYS))
                for s in truth for t in s.tasks for i, m in enumerate(t.moves)]
    assert len(expected) > 250
    assert _rows(tables["moves"], cols) == expected


def test_da_counts_and_texts_match(case: tuple[list[synth.Session], dict[str, pd.DataFrame]]) -> None:
    truth, tables = case
    utts = [(s.session_id, t.task_id, m) for s in truth for t in s.tasks for m in t.moves if m.da]
    da = tables["da_examples"]
    assert Counter(da["label"]) == Counter(m.da for _, _, m in utts)
    assert _rows(da, ["session_id", "task_id", "speaker", "text", "label"]) == [
        (sid, tid, m.speaker, m.text, m.da) for sid, tid, m in utts]
    assert not da["augmented"].any() and da["split"].isna().all()


def test_pympi_reads_what_the_parser_reads(fixture_case: tuple[list[synth.Session], dict[str, pd.DataFrame]]) -> None:
    """An independent EAF reader sees the same tiers and annotation values as the parser's tables."""
    pympi = pytest.importorskip("pympi")
    _, tables = fixture_case
    names = TierNames()
    moves, tasks = tables["moves"], tables["tasks"]
    for sid in tables["sessions"]["session_id"]:
        eaf = pympi.Elan.Eaf(str(FIXTURE / f"{sid}.eaf"))
        assert set(eaf.get_tier_names()) == {names.name(k, sp) for k in ("utt", "da", "ref", "point", "ho")
                                             for sp in ("ELD", "HEL")} | {"task"} | {
            synth.clean_tier_name(names, sp) for sp in ("ELD", "HEL")}
        for sp in ("ELD", "HEL"):
            own = moves[(moves["session_id"] == sid) & (moves["speaker"] == sp)]
            data = lambda kind: sorted(eaf.get_annotation_data_for_tier(names.name(kind, sp)))  # noqa: E731
            said = own[own["text"].notna()]
            assert [a[2] for a in data("utt")] == list(said["text"])
            assert [(a[3], a[2]) for a in data("da")] == _rows(said, ["text", "da"])
            tokens = [(a[3], [re.match(r"([a-z]+)([=~])(\S+)$", kv).groups() for kv in a[2].split()])
                      for a in data("ref")]   # key=value: explicit (ref_*); key~value: intent level only
            refs = [(text, {k: v for k, flag, v in kvs if flag == "="}) for text, kvs in tokens]
            intents = [(text, {k: v for k, _, v in kvs}) for text, kvs in tokens]
            for level, got in (("ref", refs), ("intent", intents)):
                parsed = [(text, {k: v for k, v in zip(reftier.REF_KEYS, slots) if v is not None})
                          for text, *slots in _rows(said, ["text", f"{level}_type", f"{level}_attribute",
                                                           f"{level}_location", f"{level}_object"]) if any(slots)]
                assert [r for r in got if r[1]] == parsed
            assert [a[2] for a in data("point")] == list(own["point_target"].dropna())
            assert [a[2] for a in data("ho")] == [f"{a} {t}" for a, t in _rows(own[own["ho_action"].notna()],
                                                                                ["ho_action", "ho_target"])]
        mine = tasks[tasks["session_id"] == sid]
        assert sorted(eaf.get_annotation_data_for_tier("task")) == [
            (round(a * 1000), round(b * 1000), f"find {o} at {loc}")
            for a, b, o, loc in _rows(mine, ["start_s", "end_s", "target_object", "target_location"])]
