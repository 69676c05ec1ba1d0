"""The EAF parser on valid hand-built files: rows, grouping rules, schema, determinism, atomicity."""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest
from eaf_builder import EafBuilder, sample_session
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from corpus_tools.cli import main
from corpus_tools.core.config import CorpusConfig, TierNames
from corpus_tools.core.tables import MARKER, SCHEMA_KEY, SCHEMA_VERSION, SCHEMAS, read_df
from corpus_tools.corpus.parse import (
    TABLES,
    parse_corpus,
    parse_corpus_summary,
    parse_file,
    write_tables,
)

XSD = Path(__file__).resolve().parents[2] / "shared" / "schemas" / "EAFv3.0.xsd"
CFG = CorpusConfig()
MOVE_COLS = ["task_id", "move_idx", "speaker", "start_s", "end_s", "text", "da", "point_target",
             "ho_action", "ho_target", "ref_type", "ref_attribute", "ref_location", "ref_object"]


def write_raw(tmp_path: Path, *builders: EafBuilder) -> Path:
    raw = tmp_path / "raw"
    raw.mkdir(parents=True, exist_ok=True)
    for i, b in enumerate(builders):
        b.write(raw / f"s{i}.eaf")
    return raw


def rows(df: pd.DataFrame, cols: list[str]) -> list[tuple]:
    """Rows as tuples with missing values as None (pandas shows them as NaN)."""
    def clean(v):
        return None if v is None or (isinstance(v, float) and math.isnan(v)) else v
    return [tuple(clean(v) for v in r) for r in df[cols].itertuples(index=False)]


def test_sample_session_rows(tmp_path: Path) -> None:
    tables = parse_corpus(write_raw(tmp_path, sample_session()), CFG)
    n = None
    assert rows(tables["moves"], MOVE_COLS) == [
        (0, 0, "ELD", 0.5, 2.0, "can you bring me the red cup", "instruct", n, n, n, "cup", "red", n, "red-cup"),
        (0, 1, "HEL", 2.5, 3.5, "where is it", "query-w", n, n, n, n, n, n, n),
        (0, 2, "ELD", 4.0, 5.0, "over there", "instruct", "shelf", n, n, n, n, "shelf", n),
        (0, 3, "HEL", 6.0, 7.0, n, n, n, "open", "shelf", n, n, n, n),
        (0, 4, "ELD", 8.0, 9.0, "no sorry in the drawer", "clarify", n, n, n, n, n, "drawer", n),
        (0, 5, "HEL", 10.0, 11.0, n, n, n, "open", "drawer", n, n, n, n),
        (0, 6, "HEL", 12.0, 13.0, "this one", "query-yn", n, "show", "red-cup", n, n, n, n),
        (0, 7, "ELD", 13.5, 14.0, "yes", "reply-y", n, n, n, n, n, n, n),
        (0, 8, "HEL", 15.0, 16.0, n, n, n, "hand-over", "red-cup", n, n, n, n),
    ]
    assert set(tables["moves"]["session_id"]) == {"s0"}
    assert rows(tables["tasks"], list(SCHEMAS["tasks"].names)) == [
        ("s0", 0, 0.0, 20.0, "red-cup", "cup", "red", "drawer", True, 9)]
    sess = tables["sessions"].iloc[0]
    assert (sess.session_id, sess.source_file, sess.n_tasks, sess.duration_s) == ("s0", "s0.eaf", 1, 20.0)
    assert len(sess.source_sha256) == 64
    da = tables["da_examples"]
    assert list(da["label"]) == ["instruct", "query-w", "instruct", "clarify", "query-yn", "reply-y"]
    assert list(da["text"]) == [t for t in tables["moves"]["text"] if isinstance(t, str)]
    assert rows(da, ["session_id", "task_id", "speaker", "split", "augmented", "source_row"])[0] == (
        "s0", 0, "ELD", None, False, None)


def test_overlap_rules_and_order(tmp_path: Path) -> None:
    b = EafBuilder()
    b.task(0, 30_000, "find blue-ball at shelf")
    b.utt("ELD", 1_000, 3_000, "that one there", "instruct")
    b.point("ELD", 1_200, 1_800, "shelf")        # overlaps 600 ms: loses, own move
    b.point("ELD", 2_000, 2_900, "blue-ball")    # overlaps 900 ms: attached
    b.point("ELD", 3_000, 3_500, "drawer")       # only touches the utterance: own move
    b.utt("HEL", 1_500, 2_500, "mm", "acknowledge")  # the other speaker's speech takes no ELD pointing
    b.utt("ELD", 4_000, 5_000, "and then", "explain")
    b.utt("ELD", 5_200, 7_000, "this", "instruct")
    b.point("ELD", 4_800, 5_600, "cabinet")      # 200 ms on "and then", 400 ms on "this": goes to "this"
    b.utt("HEL", 8_000, 9_000, "here you go", "explain")
    b.ho("HEL", 8_500, 9_500, "hand-over blue-ball")
    b.ho("HEL", 9_500, 10_000, "close shelf")    # no speech: own move
    b.utt("HEL", 11_000, 12_000, "okay", "acknowledge")
    b.utt("ELD", 11_000, 11_500, "thanks", "acknowledge")  # same start: ELD sorts first
    b.point("HEL", 13_000, 14_000, "shelf")
    b.ho("HEL", 13_000, 13_500, "open shelf")    # same speaker and start: the earlier end first
    moves = parse_corpus(write_raw(tmp_path, b), CFG)["moves"]
    cols = ["move_idx", "speaker", "start_s", "end_s", "text", "point_target", "ho_action", "ho_target"]
    n = None
    assert rows(moves, cols) == [
        (0, "ELD", 1.0, 3.0, "that one there", "blue-ball", n, n),
        (1, "ELD", 1.2, 1.8, n, "shelf", n, n),
        (2, "HEL", 1.5, 2.5, "mm", n, n, n),
        (3, "ELD", 3.0, 3.5, n, "drawer", n, n),
        (4, "ELD", 4.0, 5.0, "and then", n, n, n),
        (5, "ELD", 4.8, 7.0, "this", "cabinet", n, n),  # a move spans all its parts
        (6, "HEL", 8.0, 9.5, "here you go", n, "hand-over", "blue-ball"),
        (7, "HEL", 9.5, 10.0, n, n, "close", "shelf"),
        (8, "ELD", 11.0, 11.5, "thanks", n, n, n),
        (9, "HEL", 11.0, 12.0, "okay", n, n, n),
        (10, "HEL", 13.0, 13.5, n, n, "open", "shelf"),
        (11, "HEL", 13.0, 14.0, n, "shelf", n, n),
    ]


def test_success_needs_hel_hand_over_of_the_target_inside_the_task(tmp_path: Path) -> None:
    b = EafBuilder()
    b.task(0, 10_000, "find red-cup at drawer")
    b.ho("HEL", 1_000, 2_000, "hand-over blue-ball")          # wrong object
    b.task(10_000, 20_000, "find blue-ball at shelf")
    b.ho("ELD", 11_000, 12_000, "hand-over blue-ball")        # wrong speaker
    b.task(20_000, 30_000, "find green-plate at cabinet")
    b.ho("HEL", 29_000, 31_000, "hand-over green-plate")      # starts inside: counts
    b.ho("HEL", 35_000, 36_000, "hand-over white-spoon")      # between tasks
    b.task(40_000, 50_000, "find white-spoon at drawer")
    tables, summary = parse_corpus_summary(write_raw(tmp_path, b), CFG)
    tasks = tables["tasks"]
    assert list(tasks["success"]) == [False, False, True, False]
    assert list(tasks["n_moves"]) == [1, 1, 1, 0]
    assert list(tasks["task_id"]) == [0, 1, 2, 3]
    assert (summary.successful_tasks, summary.moves_outside_tasks) == (1, 1)


def test_nulls_and_referents(tmp_path: Path) -> None:
    b = EafBuilder()
    b.task(0, 20_000, "find red-cup at drawer")
    b.utt("ELD", 1_000, 2_000, "the red one", "clarify", "object=red-cup")
    b.utt("ELD", 3_000, 4_000, "a red cup", "instruct", "color=red type=cup")
    b.utt("ELD", 5_000, 6_000, "cup in the drawer", "instruct", "location=drawer type=cup")
    b.utt("ELD", 7_000, 8_000, "um", None, "")                  # no DA, empty referents
    b.utt("HEL", 9_000, 10_000, "", None)                        # empty text, no DA
    b.utt("ELD", 11_000, 12_000, "red cup", "instruct", "object=red-cup type=cup color=red")
    tables = parse_corpus(write_raw(tmp_path, b), CFG)
    cols = ["text", "da", "ref_type", "ref_attribute", "ref_location", "ref_object"]
    n = None
    assert rows(tables["moves"], cols) == [
        ("the red one", "clarify", n, n, n, "red-cup"),
        ("a red cup", "instruct", "cup", "red", n, "red-cup"),
        ("cup in the drawer", "instruct", "cup", n, "drawer", n),
        ("um", n, n, n, n, n),
        (n, n, n, n, n, n),
        ("red cup", "instruct", "cup", "red", n, "red-cup"),
    ]
    assert list(tables["da_examples"]["text"]) == ["the red one", "a red cup", "cup in the drawer", "red cup"]


def test_moves_outside_tasks_dropped_but_their_das_kept(tmp_path: Path) -> None:
    b = EafBuilder()
    b.utt("ELD", 0, 900, "hello", "ready")                      # before the first task
    b.task(1_000, 5_000, "find red-cup at drawer")
    b.utt("ELD", 1_000, 2_000, "red cup please", "instruct")
    b.utt("HEL", 5_000, 5_800, "all right", "acknowledge")       # starts at the task's end: outside
    b.point("HEL", 5_900, 6_000, "drawer")                       # outside, no DA
    b.task(6_000, 9_000, "find blue-ball at shelf")
    b.utt("HEL", 6_500, 7_000, "what now", "query-w")
    raw = write_raw(tmp_path, b)
    tables, summary = parse_corpus_summary(raw, CFG)
    assert rows(tables["moves"], ["task_id", "move_idx", "text"]) == [(0, 0, "red cup please"), (1, 0, "what now")]
    assert rows(tables["da_examples"], ["text", "task_id"]) == [
        ("hello", None), ("red cup please", 0), ("all right", None), ("what now", 1)]
    assert (summary.moves_outside_tasks, summary.da_outside_tasks) == (3, 2)
    assert summary.moves == {"ELD": 1, "HEL": 1}
    report = tmp_path / "report.json"
    assert main(["parse", str(raw), "--out", str(tmp_path / "out"), "--report", str(report)]) == 0
    data = json.loads(report.read_text(encoding="utf-8"))
    assert data["moves_outside_tasks"] == 3
    assert data["da_counts"] == {"acknowledge": 1, "instruct": 1, "query-w": 1, "ready": 1}
    assert data["da_examples"] == len(tables["da_examples"]) == 4


def test_cli_writes_tables_with_schema_metadata(tmp_path: Path) -> None:
    raw = write_raw(tmp_path, sample_session(), sample_session(offset_ms=5_000))
    out = tmp_path / "processed" / "fixture"
    assert main(["parse", str(raw), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted([MARKER] + [f"{t}.parquet" for t in TABLES])
    for name in TABLES:
        schema = pq.read_schema(out / f"{name}.parquet")
        assert schema.metadata[SCHEMA_KEY] == SCHEMA_VERSION.encode()
        assert schema.names == SCHEMAS[name].names
        assert [f.type for f in schema] == [f.type for f in SCHEMAS[name]]
        read_df(out / f"{name}.parquet", name)
    assert list(read_df(out / "sessions.parquet")["session_id"]) == ["s0", "s1"]
    assert not [p for p in out.parent.iterdir() if p.name != "fixture"]  # no temp folder left


def test_parsing_twice_gives_identical_bytes(tmp_path: Path) -> None:
    raw = write_raw(tmp_path, sample_session(), sample_session(offset_ms=30_000))
    for out in ("a", "b"):
        assert main(["parse", str(raw), "--out", str(tmp_path / out)]) == 0
    for name in TABLES:
        assert (tmp_path / "a" / f"{name}.parquet").read_bytes() == (tmp_path / "b" / f"{name}.parquet").read_bytes()


def test_error_in_second_file_leaves_previous_outputs_untouched(tmp_path: Path) -> None:
    raw, out = write_raw(tmp_path, sample_session()), tmp_path / "out"
    assert main(["parse", str(raw), "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    bad = sample_session()
    bad.point("ELD", 30_000, 31_000, "garage")
    bad.write(raw / "s1.eaf")
    assert main(["parse", str(raw), "--out", str(out)]) == 2
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "raw"]


def test_rerun_replaces_all_four_tables(tmp_path: Path) -> None:
    out = tmp_path / "out"
    write_tables(parse_corpus(write_raw(tmp_path / "one", sample_session()), CFG), out)
    two = write_raw(tmp_path / "two", sample_session(), sample_session(offset_ms=1))
    assert main(["parse", str(two), "--out", str(out)]) == 0
    assert len(read_df(out / "sessions.parquet", "sessions")) == 2
    assert len(read_df(out / "tasks.parquet", "tasks")) == 2
    assert len(read_df(out / "moves.parquet", "moves")) == 18
    assert len(read_df(out / "da_examples.parquet", "da_examples")) == 12


def test_tier_names_mapped_by_config(tmp_path: Path, capsys) -> None:
    names = TierNames(utt="{speaker} utterance", da="{speaker} DA", ref="{speaker} referents",
                      point="{speaker} pointing", ho="{speaker} handling", task="Find episode")
    raw = write_raw(tmp_path, sample_session(EafBuilder(names)))
    assert main(["parse", str(raw), "--out", str(tmp_path / "out")]) == 2
    assert "missing required tier 'ELD-utt'" in capsys.readouterr().err
    cfg = tmp_path / "corpus.yaml"
    cfg.write_text("tiers:\n" + "".join(f'  {k}: "{getattr(names, k)}"\n'
                                        for k in ("utt", "da", "ref", "point", "ho", "task")), encoding="utf-8")
    assert main(["parse", str(raw), "--out", str(tmp_path / "out"), "--config", str(cfg)]) == 0
    mapped = read_df(tmp_path / "out" / "moves.parquet", "moves")
    default = parse_corpus(write_raw(tmp_path / "default", sample_session()), CFG)["moves"]
    pd.testing.assert_frame_equal(mapped, default)


def test_other_tiers_and_encodings_accepted(tmp_path: Path) -> None:
    b = sample_session(EafBuilder(time_units=None))
    extra = b.raw_tier("comments")
    b.aligned(extra, 0, 60_000, "free text & anything, even café")
    raw = tmp_path / "raw"
    raw.mkdir()
    text = b.xml()
    (raw / "bom.eaf").write_bytes(b"\xef\xbb\xbf" + text.encode("utf-8"))
    (raw / "utf16.eaf").write_bytes(text.replace('encoding="UTF-8"', 'encoding="UTF-16"').encode("utf-16"))
    tables = parse_corpus(raw, CFG)
    assert list(tables["sessions"]["duration_s"]) == [60.0, 60.0]
    assert len(tables["moves"]) == 18


def test_both_xml_readers_give_the_same_tables(tmp_path: Path) -> None:
    """A file without DOCTYPE goes to the C parser, one with it (here an inert one, and one only
    named in a comment) to defusedxml: the same annotations give the same rows either way."""
    text = sample_session().xml()
    head, sep, body = text.partition("?>")
    assert sep and "<!DOCTYPE" not in text
    variants = {"plain": text, "doctype": f"{head}?>\n<!DOCTYPE ANNOTATION_DOCUMENT>{body}",
                "comment": f"{head}?>\n<!-- no <!DOCTYPE here -->{body}"}
    tables = {}
    for name, variant in variants.items():
        raw = tmp_path / name
        raw.mkdir()
        (raw / "s.eaf").write_text(variant, encoding="utf-8")
        tables[name] = parse_corpus(raw, CFG)
    for name in ("doctype", "comment"):
        for table in TABLES:
            pd.testing.assert_frame_equal(tables[name][table].drop(columns="source_sha256", errors="ignore"),
                                          tables["plain"][table].drop(columns="source_sha256", errors="ignore"))
    assert len(tables["plain"]["moves"]) == 9


def test_parse_file_returns_one_session(tmp_path: Path) -> None:
    path = sample_session().write(tmp_path / "one.eaf")
    session = parse_file(path, CFG)
    assert session.session_id == "one"
    assert session.columns["tasks"]["success"] == [True]
    assert session.stats.utterances == 6 and sum(session.stats.moves.values()) == 9


def test_builder_output_is_valid_eaf() -> None:
    """The test helper writes what ELAN and other readers accept."""
    from pympi.Elan import Eaf

    xml = sample_session().xml()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "s.eaf"
        path.write_text(xml, encoding="utf-8")
        eaf = Eaf(str(path))
    assert len(eaf.get_annotation_data_for_tier("ELD-utt")) == 4
    assert [a[2] for a in eaf.get_ref_annotation_data_for_tier("HEL-da")] == ["query-w", "query-yn"]
    if not XSD.exists():
        pytest.skip("EAF 3.0 schema not available")
    from lxml import etree

    schema = etree.XMLSchema(etree.parse(str(XSD)))
    assert schema.validate(etree.fromstring(xml.encode("utf-8"))), schema.error_log


_span = st.tuples(st.integers(0, 60), st.integers(1, 12)).map(lambda t: (t[0] * 100, (t[0] + t[1]) * 100))


def _non_overlapping(spans: list[tuple[int, int]]) -> list[tuple[int, int]]:
    kept: list[tuple[int, int]] = []
    for s, e in sorted(spans):
        if not kept or s >= kept[-1][1]:
            kept.append((s, e))
    return kept


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(utts=st.lists(_span, max_size=6), points=st.lists(_span, max_size=6), hos=st.lists(_span, max_size=6))
def test_every_gesture_lands_in_exactly_one_move(tmp_path: Path, utts, points, hos) -> None:
    b = EafBuilder()
    b.task(0, 8_000, "find red-cup at drawer")
    utts, points, hos = _non_overlapping(utts), _non_overlapping(points), _non_overlapping(hos)
    for s, e in utts:
        b.utt("ELD", s, e, "there", "instruct")
    for s, e in points:
        b.point("ELD", s, e, "drawer")
    for s, e in hos:
        b.ho("ELD", s, e, "open drawer")
    moves = parse_file(b.write(tmp_path / "h.eaf"), CFG).columns["moves"]
    assert moves["text"].count("there") == len(utts)
    assert moves["point_target"].count("drawer") == len(points)
    assert moves["ho_action"].count("open") == len(hos)
    assert len(moves["text"]) == len(utts) + len(points) + len(hos) - sum(
        1 for m in zip(moves["text"], moves["point_target"], moves["ho_action"]) for part in m[1:]
        if m[0] is not None and part is not None)
    assert moves["move_idx"] == list(range(len(moves["move_idx"])))
    assert moves["start_s"] == sorted(moves["start_s"])
