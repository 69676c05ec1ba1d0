"""Anvil input to `parse` and `synth --format anvil`: hand-written files in every track layout give
the tables of the equivalent ELAN file, the synthetic EAF/Anvil round trip is identical, and
malformed Anvil input is one error line (file, track, element) with exit 2 and nothing written."""

from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd
import pytest
from eaf_builder import EafBuilder
from test_parse_errors import BILLION_LAUGHS

from corpus_tools.cli import main
from corpus_tools.core.config import CorpusConfig
from corpus_tools.corpus.anvil import load_anvil_mapping
from corpus_tools.corpus.parse import TABLES, parse_corpus

DATA = Path(__file__).parent / "data" / "anvil"
LINKED_CONFIG = DATA / "linked" / "anvil.yaml"
ANNOTATOR_CONFIG = DATA / "annotator" / "anvil.yaml"
SOURCE_COLUMNS = ["source_file", "source_sha256"]


def assert_same_tables(got: dict[str, pd.DataFrame], want: dict[str, pd.DataFrame]) -> None:
    """Every table equal, except the sessions' file name and checksum (the files differ)."""
    for name in TABLES:
        a, b = got[name], want[name]
        if name == "sessions":
            a, b = a.drop(columns=SOURCE_COLUMNS), b.drop(columns=SOURCE_COLUMNS)
        pd.testing.assert_frame_equal(a, b, check_exact=True)


def eaf_tables(builder: EafBuilder, stem: str, tmp_path: Path) -> dict[str, pd.DataFrame]:
    raw = tmp_path / "eaf"
    builder.write(raw / f"{stem}.eaf")
    return parse_corpus(raw, CorpusConfig())


def test_primary_layout_matches_the_equivalent_eaf(tmp_path: Path) -> None:
    """ISO-8859-1 file, DA and referent as attributes of the utterance elements, a missing spec file."""
    b = EafBuilder()
    b.task(0, 10_000, "find red-cup at drawer")
    b.utt("ELD", 100, 1_000, "the red cup please se\u00f1or", "instruct", "type=cup color=red")
    b.point("ELD", 200, 800, "drawer")
    b.utt("ELD", 5_000, 6_000, "yes that one", "reply-y")
    b.utt("HEL", 1_500, 2_500, "okay", "acknowledge")
    b.ho("HEL", 3_000, 4_000, "open drawer")
    b.ho("HEL", 7_000, 8_000, "hand-over red-cup")
    got = parse_corpus(DATA / "primary", CorpusConfig())
    assert_same_tables(got, eaf_tables(b, "session_a", tmp_path))
    assert got["moves"]["text"].iloc[0] == "the red cup please se\u00f1or"
    assert got["sessions"]["source_file"].tolist() == ["session_a.anvil"]


def test_linked_layout_with_spec_matches_the_equivalent_eaf(tmp_path: Path) -> None:
    """primarypoint anchors + span utterances, singleton DA tracks, a subdivision pointing track,
    and the spec's ValueSet, Boolean and Number attributes."""
    b = EafBuilder()
    b.task(0, 12_000, "find blue-ball at shelf")
    b.utt("ELD", 500, 1_200, "where is the blue ball", "query-w", "type=ball color=blue")
    b.utt("ELD", 5_000, 6_500, "yes that one", "reply-y")
    b.utt("HEL", 2_000, 3_000, "it is on the shelf", "explain")
    b.point("HEL", 2_000, 2_800, "shelf")
    b.ho("HEL", 7_000, 8_000, "take-out blue-ball")
    b.ho("HEL", 9_000, 10_000, "hand-over blue-ball")
    b.aligned(b.raw_tier("HEL-gesture", "gesture"), 1_800, 3_200, "deictic")  # the unmapped parent track
    got = parse_corpus(DATA / "linked", CorpusConfig(), load_anvil_mapping(LINKED_CONFIG))
    assert_same_tables(got, eaf_tables(b, "session_b", tmp_path))
    moves = got["moves"]
    assert moves.loc[moves["speaker"] == "HEL", "point_target"].dropna().tolist() == ["shelf"]
    assert got["tasks"]["success"].tolist() == [True]


@pytest.mark.parametrize("config", [None, "singleton"])
def test_synth_round_trip_eaf_and_anvil_give_identical_tables(tmp_path: Path, config: str | None) -> None:
    args = ["--sessions", "2", "--seed", "11"]
    if config:
        cfg = tmp_path / "anvil.yaml"
        shutil.copy(LINKED_CONFIG, cfg)  # DA and referent on a singleton track
        args += ["--config", str(cfg)]
    assert main(["synth", *args, "--out", str(tmp_path / "eaf")]) == 0
    assert main(["synth", *args, "--format", "anvil", "--out", str(tmp_path / "anvil")]) == 0
    assert sorted(p.name for p in (tmp_path / "anvil").glob("*.anvil")) == ["session_000.anvil", "session_001.anvil"]
    if config:
        assert 'type="singleton"' in (tmp_path / "anvil" / "session_000.anvil").read_text(encoding="utf-8")
    for fmt in ("eaf", "anvil"):
        assert main(["parse", str(tmp_path / fmt), "--out", str(tmp_path / f"t_{fmt}"),
                     *(["--config", str(tmp_path / "anvil.yaml")] if config else [])]) == 0
    tables = {fmt: {n: pd.read_parquet(tmp_path / f"t_{fmt}" / f"{n}.parquet") for n in TABLES}
              for fmt in ("eaf", "anvil")}
    assert len(tables["anvil"]["moves"]) > 50
    assert_same_tables(tables["anvil"], tables["eaf"])


def test_a_folder_may_mix_eaf_and_anvil(tmp_path: Path) -> None:
    raw = tmp_path / "raw"
    shutil.copytree(DATA / "primary", raw)
    b = EafBuilder()
    b.task(0, 5_000, "find blue-ball at shelf")
    b.utt("ELD", 100, 900, "the ball", "instruct")
    b.write(raw / "session_z.eaf")
    tables = parse_corpus(raw, CorpusConfig())
    assert tables["sessions"]["source_file"].tolist() == ["session_a.anvil", "session_z.eaf"]
    b.write(raw / "session_a.eaf")
    with pytest.raises(Exception, match="session_a.eaf and session_a.anvil"):
        parse_corpus(raw, CorpusConfig())


def test_annotator_layout_comments_absent_optional_tracks_and_a_two_attribute_ho(tmp_path: Path) -> None:
    """A hand-written file as annotators write Anvil: <comment> children on elements, the elder
    without an H-O track and the helper without a pointing track, H-O as Action + Target."""
    b = EafBuilder()
    b.task(0, 8_000, "find green-bottle at cabinet")
    b.utt("ELD", 400, 1_600, "could you get me the green bottle", "instruct", "type=bottle color=green")
    b.point("ELD", 900, 1_400, "cabinet")
    b.utt("ELD", 6_200, 6_900, "yes thanks", "reply-y")
    b.utt("HEL", 2_000, 2_800, "in the cabinet", "check", "location=cabinet")
    b.ho("HEL", 3_100, 3_900, "open cabinet")
    b.ho("HEL", 4_200, 5_000, "take-out green-bottle")
    b.ho("HEL", 5_300, 6_000, "hand-over green-bottle")
    got = parse_corpus(DATA / "annotator", CorpusConfig(), load_anvil_mapping(ANNOTATOR_CONFIG))
    assert_same_tables(got, eaf_tables(b, "session_c", tmp_path))
    moves = got["moves"]
    assert moves["ho_action"].dropna().tolist() == ["open", "take-out", "hand-over"]
    assert moves["ho_target"].dropna().tolist() == ["cabinet", "green-bottle", "green-bottle"]


ANNOTATOR = (DATA / "annotator" / "session_c.anvil").read_text(encoding="utf-8")


@pytest.mark.parametrize("old, new, expected", [
    ('<attribute name="Target">green-bottle</attribute>\n        <comment>', '<comment>',
     ("track Helper.HO, element 1", "'Target'", "missing")),
    ('<track name="Helper.words"', '<track name="Helper.speech"', ("missing mapped track 'Helper.words'",)),
    ("<comment>relieved</comment>", "<remark>relieved</remark>", ("track Elder.words, element 1", "<remark>")),
])
def test_malformed_annotator_anvil_is_one_line(old: str, new: str, expected: tuple[str, ...], tmp_path: Path,
                                               capsys) -> None:
    """A template attribute missing from an element, a required track absent, an unknown child."""
    assert old in ANNOTATOR
    raw = tmp_path / "raw"
    raw.mkdir()
    (raw / "session_c.anvil").write_text(ANNOTATOR.replace(old, new, 1), encoding="utf-8")
    rc = main(["parse", str(raw), "--out", str(tmp_path / "out"), "--config", str(ANNOTATOR_CONFIG)])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    for part in ("session_c.anvil", *expected):
        assert part in err, (part, err)
    assert not (tmp_path / "out").exists()


LINKED = (DATA / "linked" / "session_b.anvil").read_text(encoding="utf-8")

#: name -> (old, new, strings the error line must hold)
MALFORMED = {
    "dangling singleton ref": ('<el index="1" ref="1">', '<el index="1" ref="7">',
                               ("track ELD.acts, element 1", "dangling")),
    "span end before start": ('<el index="1" start="2" end="3">', '<el index="1" start="3" end="2">',
                              ("track ELD.speech, element 1", "before its start")),
    "unknown ValueSet value": ("<attribute name=\"da\">explain</attribute>", "<attribute name=\"da\">grumble</attribute>",
                               ("track HEL.acts, element 0", "grumble", "ValueSet")),
    "bad Boolean": ("<attribute name=\"confident\">true</attribute>", "<attribute name=\"confident\">maybe</attribute>",
                    ("track HEL.acts, element 0", "Boolean")),
    "bad Number": ("<attribute name=\"strength\">0.75</attribute>", "<attribute name=\"strength\">strong</attribute>",
                   ("track HEL.gesture, element 0", "Number")),
    "missing mapped track": ('<track name="HEL.acts" type="singleton"', '<track name="HEL.dialogue-acts" type="singleton"',
                             ("HEL.acts", "missing mapped track")),
    "non-numeric time": ('<el index="2" time="5.0" />', '<el index="2" time="five" />',
                         ("track ELD.beats, element 2", "'five'")),
    "subdivision outside its parent": ('<el index="0" ref="0" start="2.0" end="2.8">',
                                       '<el index="0" ref="0" start="2.0" end="3.5">',
                                       ("track HEL.pointing, element 0", "outside its parent")),
    "unknown DA without spec": ("<attribute name=\"da\">reply-y</attribute>", "<attribute name=\"da\">grumble</attribute>",
                                ("ELD.acts", "ELD.acts[1]", "unknown DA tag")),
}

#: cases run without the spec file (the head names it, but it is absent: not read)
WITHOUT_SPEC = {"missing mapped track", "unknown DA without spec"}


def _run_bad(tmp_path: Path, text: bytes, with_spec: bool, capsys) -> tuple[int, str, Path]:
    raw = tmp_path / "raw"
    raw.mkdir()
    (raw / "a_good.anvil").write_text(LINKED, encoding="utf-8")  # a good file first: nothing may be written
    if with_spec:
        shutil.copy(DATA / "linked" / "findtask.spec.xml", raw)
    (raw / "session_b.anvil").write_bytes(text)
    out = tmp_path / "out"
    rc = main(["parse", str(raw), "--out", str(out), "--config", str(LINKED_CONFIG)])
    return rc, capsys.readouterr().err, out


@pytest.mark.parametrize("name", sorted(MALFORMED))
def test_malformed_anvil_exits_2_naming_file_track_and_element(name: str, tmp_path: Path, capsys) -> None:
    old, new, expected = MALFORMED[name]
    assert old in LINKED
    text = LINKED.replace(old, new, 1)
    rc, err, out = _run_bad(tmp_path, text.encode("utf-8"), name not in WITHOUT_SPEC, capsys)
    assert rc == 2
    assert len(err.strip().splitlines()) == 1, err
    for part in ("session_b.anvil", *expected):
        assert part in err, (part, err)
    assert not out.exists()


@pytest.mark.parametrize("text, expected", [
    (BILLION_LAUGHS.replace("ANNOTATION_DOCUMENT", "annotation").encode(), "entity"),
    (LINKED.replace("yes that one", "s\u00ed").encode("iso-8859-1"), "not valid utf-8"),
    (b'<?xml version="1.0"?><ANNOTATION_DOCUMENT/>', "not an Anvil <annotation>"),
])
def test_unsafe_or_mislabelled_anvil_is_refused(text: bytes, expected: str, tmp_path: Path, capsys) -> None:
    rc, err, out = _run_bad(tmp_path, text, True, capsys)
    assert rc == 2 and expected in err and "session_b.anvil" in err
    assert not out.exists()


@pytest.mark.parametrize("section, expected", [
    ("anvil:\n  utt: {track: null, attribute: text}\n", "the utt layer needs a track"),
    ("anvil:\n  ref: {track: '{speaker}.speech', attribute: da}\n", "both read attribute 'da'"),
    ("anvil:\n  point: {track: '{speaker}.speech', attribute: target}\n", "a track of its own"),
    ("anvil:\n  gesture: {track: g, attribute: x}\n", "unknown key(s) in the anvil section"),
    ("anvil:\n  ho: {track: '{speaker}.HO', attribute: '{Action} {Target'}\n", "must name each attribute as {Name}"),
    ("anvil:\n  ref: {track: '{speaker}.speech', attribute: '{da} {Target}'}\n", "both read attribute 'da'"),
])
def test_bad_anvil_mapping_is_one_error_line(section: str, expected: str, tmp_path: Path, capsys) -> None:
    cfg = tmp_path / "c.yaml"
    cfg.write_text(section)
    assert main(["parse", str(DATA / "primary"), "--out", str(tmp_path / "out"), "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert expected in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()
