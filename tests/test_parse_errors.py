"""Malformed input to `corpus-tools parse`: exit 2, one stderr line naming file/tier/id, no output."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import pytest
from eaf_builder import EafBuilder

from corpus_tools.cli import main

BAD = "b_bad.eaf"


def base() -> EafBuilder:
    """A minimal valid session; each case adds or edits one thing."""
    b = EafBuilder()
    b.task(0, 10_000, "find red-cup at drawer")
    b.utt("ELD", 100, 1_000, "the red cup please", "instruct", "type=cup color=red")
    b.utt("HEL", 1_500, 2_500, "okay", "acknowledge")
    b.ho("HEL", 3_000, 4_000, "hand-over red-cup")
    return b


@dataclass(frozen=True)
class Case:
    """`write(raw)` puts the bad input into raw and returns what the error line must name."""

    name: str
    write: Callable[[Path], tuple[str, ...]]


def doc(mutate: Callable[[EafBuilder], tuple[str, ...]]) -> Callable[[Path], tuple[str, ...]]:
    """Write a good file and a bad one made by `mutate` (returns the expected tier/id strings)."""
    def write(raw: Path) -> tuple[str, ...]:
        base().write(raw / "a_good.eaf")
        b = base()
        expected = mutate(b)
        b.write(raw / BAD)
        return (BAD, *expected)
    return write


def raw_bytes(make: Callable[[], bytes], *expected: str) -> Callable[[Path], tuple[str, ...]]:
    def write(raw: Path) -> tuple[str, ...]:
        base().write(raw / "a_good.eaf")
        (raw / BAD).write_bytes(make())
        return (BAD, *expected)
    return write


def edited(old: str, new: str, *expected: str) -> Callable[[Path], tuple[str, ...]]:
    """The base document with one literal edit."""
    def make() -> bytes:
        text = base().xml()
        assert old in text
        return text.replace(old, new, 1).encode("utf-8")
    return raw_bytes(make, *expected)


BILLION_LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE lolz [
 <!ENTITY lol "lol">
 <!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
 <!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">
 <!ENTITY lol4 "&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;">
 <!ENTITY lol5 "&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;">
 <!ENTITY lol6 "&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;">
 <!ENTITY lol7 "&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;">
 <!ENTITY lol8 "&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;">
 <!ENTITY lol9 "&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;">
]>
<ANNOTATION_DOCUMENT AUTHOR="" DATE="2024-01-01T00:00:00+00:00" VERSION="3.0">&lol9;</ANNOTATION_DOCUMENT>
"""

EXTERNAL_ENTITY = """<?xml version="1.0"?>
<!DOCTYPE ANNOTATION_DOCUMENT [ <!ENTITY x SYSTEM "file:///etc/passwd"> ]>
<ANNOTATION_DOCUMENT AUTHOR="&x;" DATE="2024-01-01T00:00:00+00:00" VERSION="3.0"/>
"""


def _unknown_da(b: EafBuilder) -> tuple[str, ...]:
    uid = b.utt("ELD", 5_000, 6_000, "hmm")
    return "ELD-da", b.reference("ELD-da", uid, "grumble"), "grumble"


def _missing_tier(b: EafBuilder) -> tuple[str, ...]:
    b.drop_tier("HEL-da")
    return ("HEL-da",)


def _dangling(b: EafBuilder) -> tuple[str, ...]:
    return "HEL-da", b.reference("HEL-da", "a999", "acknowledge"), "a999"


def _da_without_utterance(b: EafBuilder) -> tuple[str, ...]:
    other = b.utt("HEL", 5_000, 6_000, "sure")  # an utterance of the other speaker
    return "ELD-da", b.reference("ELD-da", other, "instruct"), "HEL-utt"


def _wrong_parent_tier(b: EafBuilder) -> tuple[str, ...]:
    tier = b.raw_tier("HEL-ref", "referents", parent="ELD-utt")
    b.reference(tier, "a2", "type=cup")  # a2: the ELD utterance of base()
    return "HEL-ref", "ELD-utt"


def _missing_slot(b: EafBuilder) -> tuple[str, ...]:
    aid = b.utt("ELD", 5_000, 6_000, "there")
    ts1, _ = b.slot_refs[aid]
    b.drop_slot(ts1)
    return "ELD-utt", aid, ts1


def _slot_without_value(b: EafBuilder) -> tuple[str, ...]:
    aid = b.point("ELD", 5_000, 6_000, "drawer")
    _, ts2 = b.slot_refs[aid]
    b.set_slot(ts2, None)
    return "ELD-point", aid, ts2


def _end_before_start(b: EafBuilder) -> tuple[str, ...]:
    return "HEL-utt", b.utt("HEL", 6_000, 6_000, "hm", "acknowledge")


def _overlapping_tasks(b: EafBuilder) -> tuple[str, ...]:
    return "task", b.task(9_000, 15_000, "find blue-ball at shelf"), "9.000"


def _unknown_ref_type(b: EafBuilder) -> tuple[str, ...]:
    uid = b.utt("ELD", 5_000, 6_000, "the teapot", "instruct")
    return "ELD-ref", b.reference(b.tier("ref", "ELD"), uid, "type=teapot"), "teapot"


def _unknown_point(b: EafBuilder) -> tuple[str, ...]:
    return "ELD-point", b.point("ELD", 5_000, 6_000, "fridge"), "fridge"


def _unknown_ho_action(b: EafBuilder) -> tuple[str, ...]:
    return "HEL-ho", b.ho("HEL", 5_000, 6_000, "juggle red-cup"), "juggle"


def _unknown_ho_target(b: EafBuilder) -> tuple[str, ...]:
    return "HEL-ho", b.ho("HEL", 5_000, 6_000, "open fridge"), "fridge"


def _unknown_task_value(b: EafBuilder) -> tuple[str, ...]:
    return "task", b.task(20_000, 30_000, "find purple-cup at drawer"), "purple-cup"


def _malformed_task(b: EafBuilder) -> tuple[str, ...]:
    return "task", b.task(20_000, 30_000, "fetch red-cup from drawer")


def _malformed_ref(b: EafBuilder) -> tuple[str, ...]:
    uid = b.utt("ELD", 5_000, 6_000, "a cup", "instruct")
    return "ELD-ref", b.reference(b.tier("ref", "ELD"), uid, "type cup"), "type"


def _duplicate_id(b: EafBuilder) -> tuple[str, ...]:
    b.aligned("HEL-utt", 7_000, 8_000, "again", ann_id="a2")
    return "HEL-utt", "a2", "duplicate"


def _overlap_in_tier(b: EafBuilder) -> tuple[str, ...]:
    return "ELD-utt", b.utt("ELD", 500, 1_500, "and the blue one"), "overlap"


def _two_das(b: EafBuilder) -> tuple[str, ...]:
    uid = b.utt("ELD", 5_000, 6_000, "yes", "reply-y")
    return "ELD-da", b.reference("ELD-da", uid, "acknowledge"), uid


def _da_on_empty_text(b: EafBuilder) -> tuple[str, ...]:
    return "ELD-utt", b.utt("ELD", 5_000, 6_000, "", "acknowledge")


def _ref_on_time_tier(b: EafBuilder) -> tuple[str, ...]:
    uid = b.utt("ELD", 5_000, 6_000, "it")
    return "ELD-utt", b.reference("ELD-utt", uid, "oops")


def _no_eaf(raw: Path) -> tuple[str, ...]:
    (raw / "notes.txt").write_text("not an annotation file", encoding="utf-8")
    return (raw.name, "no .eaf")


def _missing_raw(raw: Path) -> tuple[str, ...]:
    raw.rmdir()
    return (raw.name, "not found")


CASES = [
    Case("truncated-xml", raw_bytes(lambda: base().xml().encode()[:700], "malformed XML")),
    Case("entity-bomb", raw_bytes(BILLION_LAUGHS.encode, "lol", "entity")),
    Case("external-entity", raw_bytes(EXTERNAL_ENTITY.encode, "external entity", "file:///etc/passwd")),
    Case("undefined-entity-without-doctype", edited(">okay<", ">&lol9;<", "malformed XML", "undefined entity")),
    Case("entity-bomb-lowercase-doctype", raw_bytes(lambda: BILLION_LAUGHS.replace("DOCTYPE", "doctype").encode(),
                                                    "malformed XML")),
    Case("external-entity-doctype-in-comment", raw_bytes(
        lambda: EXTERNAL_ENTITY.replace("<?xml version=\"1.0\"?>", "<?xml version=\"1.0\"?><!-- x -->").encode(),
        "external entity", "file:///etc/passwd")),
    Case("latin1-declared-utf8", raw_bytes(lambda: base().xml().replace("okay", "café").encode("latin-1"),
                                           "utf-8")),
    Case("utf16-garbage", raw_bytes(lambda: b"\xff\xfe" + "<?xml ver".encode("utf-16-le") + b"\x00\xd8\x00",
                                    "utf-16")),
    Case("empty-file", raw_bytes(lambda: b"", "empty file")),
    Case("not-annotation-document", raw_bytes(lambda: b'<?xml version="1.0"?><html><body/></html>',
                                              "ANNOTATION_DOCUMENT", "html")),
    Case("time-units", edited('TIME_UNITS="milliseconds"', 'TIME_UNITS="PAL-frames"', "TIME_UNITS")),
    Case("time-value-not-integer", edited('TIME_VALUE="100"', 'TIME_VALUE="1e2"', "ts", "1e2")),
    Case("unknown-da-tag", doc(_unknown_da)),
    Case("missing-required-tier", doc(_missing_tier)),
    Case("dangling-reference", doc(_dangling)),
    Case("da-without-its-utterance", doc(_da_without_utterance)),
    Case("reference-tier-wrong-parent", doc(_wrong_parent_tier)),
    Case("unknown-time-slot", doc(_missing_slot)),
    Case("time-slot-without-value", doc(_slot_without_value)),
    Case("end-not-after-start", doc(_end_before_start)),
    Case("overlapping-tasks", doc(_overlapping_tasks)),
    Case("unknown-ref-type", doc(_unknown_ref_type)),
    Case("unknown-point-target", doc(_unknown_point)),
    Case("unknown-ho-action", doc(_unknown_ho_action)),
    Case("unknown-ho-target", doc(_unknown_ho_target)),
    Case("unknown-task-object", doc(_unknown_task_value)),
    Case("malformed-task-value", doc(_malformed_task)),
    Case("malformed-ref-syntax", doc(_malformed_ref)),
    Case("duplicate-annotation-id", doc(_duplicate_id)),
    Case("overlap-within-tier", doc(_overlap_in_tier)),
    Case("two-das-on-one-utterance", doc(_two_das)),
    Case("da-on-empty-utterance", doc(_da_on_empty_text)),
    Case("reference-annotation-on-time-aligned-tier", doc(_ref_on_time_tier)),
    Case("no-eaf-files", _no_eaf),
    Case("raw-dir-missing", _missing_raw),
]


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_input_exits_2_naming_the_problem(case: Case, tmp_path: Path, capsys) -> None:
    raw, out = tmp_path / "raw", tmp_path / "out"
    raw.mkdir()
    expected = case.write(raw)
    capsys.readouterr()
    rc = main(["parse", str(raw), "--out", str(out), "--report", str(tmp_path / "report.json")])
    err = capsys.readouterr().err
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("corpus-tools parse: error: ")
    for needle in expected:
        assert needle in lines[0], (needle, lines[0])
    if BAD in expected:
        assert "a_good.eaf" not in lines[0]
    assert not list(tmp_path.rglob("*.parquet"))
    assert not (tmp_path / "report.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["raw"] * raw.exists())


def test_clashing_tier_names_in_config(tmp_path: Path, capsys) -> None:
    raw = tmp_path / "raw"
    raw.mkdir()
    base().write(raw / "a.eaf")
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text('tiers:\n  da: "{speaker}-utt"\n', encoding="utf-8")
    assert main(["parse", str(raw), "--out", str(tmp_path / "out"), "--config", str(cfg)]) == 2
    assert "ELD-utt" in capsys.readouterr().err
