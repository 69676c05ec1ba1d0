"""The intent-level referent flag of the `{speaker}-ref` tier: `key=value` stated in the move,
`key~value` resolved from the context (docs/ANNOTATION.md); parsing, refusals and both writers."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pandas as pd
import pytest
from eaf_builder import EafBuilder

from corpus_tools.cli import main
from corpus_tools.core.config import CorpusConfig, Inventory
from corpus_tools.corpus import synth
from corpus_tools.corpus.parse import parse_corpus

CFG = CorpusConfig()
COLS = ["ref_type", "ref_attribute", "ref_location", "ref_object",
        "intent_type", "intent_attribute", "intent_location", "intent_object"]


def _session(*refs: str) -> EafBuilder:
    b = EafBuilder()
    b.task(0, 60_000, "find red-cup at drawer")
    for i, ref in enumerate(refs):
        b.utt("ELD", 1_000 + 2_000 * i, 2_000 + 2_000 * i, f"utterance {i}", "clarify", ref)
    return b


def _rows(tmp_path: Path, *refs: str) -> list[tuple[str | None, ...]]:
    raw = tmp_path / "raw"
    raw.mkdir()
    _session(*refs).write(raw / "s.eaf")
    moves = parse_corpus(raw, CFG)["moves"]
    return [tuple(None if pd.isna(v) else v for v in r) for r in moves[COLS].itertuples(index=False)]


def test_flagged_values_split_into_move_level_and_intent_level(tmp_path: Path) -> None:
    n = None
    assert _rows(tmp_path, "type~cup color=red object~red-cup", "location~shelf", "type=ball color~blue",
                 "type=cup color=red", "object=blue-plate location~drawer") == [
        (n, "red", n, n, "cup", "red", n, "red-cup"),      # "the red one": the type from the context
        (n, n, n, n, n, n, "shelf", n),                     # "no, not there" about the opened shelf
        ("ball", n, n, n, "ball", "blue", n, "blue-ball"),  # the object is derived at each level
        ("cup", "red", n, "red-cup", "cup", "red", n, "red-cup"),   # no flag: explicit at both levels
        (n, n, n, "blue-plate", n, n, "drawer", "blue-plate"),
    ]


@pytest.mark.parametrize(("value", "named"), [
    ("type~", "malformed referent"),
    ("~cup", "malformed referent"),
    ("type=~cup", "malformed referent"),
    ("type~cup~red", "malformed referent"),
    ("type~teapot", "teapot"),
    ("kind~cup", "unknown referent key"),
    ("type=cup type~cup", "given twice"),
    ("type~cup object=blue-cup", "explicit object= with an inferred type"),
    ("color~red object~blue-cup", "contradicts"),
])
def test_bad_flagged_values_exit_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                  value: str, named: str) -> None:
    raw = tmp_path / "raw"
    raw.mkdir()
    b = _session("type=cup")
    uid = b.utt("ELD", 30_000, 31_000, "bad one", "clarify")
    rid = b.reference(b.tier("ref", "ELD"), uid, value)
    b.write(raw / "bad.eaf")
    out = tmp_path / "out"
    assert main(["parse", str(raw), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bad.eaf" in err and "ELD-ref" in err and rid in err and named in err
    assert not out.exists()


@pytest.mark.parametrize("fmt", ["eaf", "anvil"])
def test_both_writers_carry_the_intent_level(tmp_path: Path, fmt: str) -> None:
    """`synth` writes the flag in ELAN and Anvil files alike; parsing gives the generator's two levels."""
    raw, tables = tmp_path / "raw", tmp_path / "tables"
    assert main(["synth", "--preset", "fixture", "--sessions", "2", "--format", fmt, "--out", str(raw)]) == 0
    assert main(["parse", str(raw), "--out", str(tables)]) == 0
    moves = pd.read_parquet(tables / "moves.parquet")
    truth = synth.generate_corpus(dataclasses.replace(synth.PRESETS["fixture"], n_sessions=2), Inventory(),
                                  synth.DEFAULT_SEED)
    expected = [(m.intent.get("type"), m.intent.get("color"), m.intent.get("location"))
                for s in truth for m in sorted((m for m in s.moves if m.text), key=lambda m: m.start_ms)]
    got = moves[moves["text"].notna()].sort_values(["session_id", "start_s"])
    assert [tuple(None if pd.isna(v) else v for v in r)
            for r in got[["intent_type", "intent_attribute", "intent_location"]].itertuples(index=False)] == expected
    assert (got["intent_type"].notna() & got["ref_type"].isna()).sum() > 0   # some inferred in context
