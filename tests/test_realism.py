"""`corpus-tools info --realism`: the measures on known inputs, and the paper preset against its targets."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from corpus_tools.cli import main
from corpus_tools.core.config import Inventory
from corpus_tools.evaluation import realism

INV = Inventory()


def _frame(rows: list[tuple[str, str, str]]) -> pd.DataFrame:
    df = pd.DataFrame(rows, columns=["session_id", "text", "da"])
    df["norm"] = [" ".join(realism.tokens(t)) for t in df["text"]]
    return df


def test_lexical_and_overlap_measures_on_a_known_corpus() -> None:
    train = _frame([("s1", "okay", "acknowledge"), ("s1", "get me the red cup please now", "instruct")])
    test = _frame([("s2", "Okay!", "acknowledge"), ("s2", "get me the blue cup please", "instruct")])
    lex = realism.lexical_measures(pd.concat([train, test]))
    assert lex["word_types"] == 9 and lex["distinct_strings_per_utterance"] == 3 / 4
    assert lex["content_da_top10_share"] == 1.0 and lex["share_over_10_words"] == 0.0
    overlap = realism.overlap_measures(train, test)
    assert overlap["test_verbatim_in_train"] == 0.5           # "okay" is seen, the blue cup is not
    assert overlap["test_4grams_in_train"] == 0.0             # "get me the blue" ... none seen


def test_split_is_seeded_and_by_session() -> None:
    ids = pd.Series([f"session_{i:03d}" for i in range(10)] * 3)
    first, again = realism.split_sessions(ids), realism.split_sessions(ids)
    assert first == again and len(first) == 2 and first < set(ids)


@pytest.mark.parametrize(("text", "point", "ho", "expected"), [
    ("the red mug in the cupboard", None, None, {"type": "cup", "color": "red", "location": "cabinet"}),
    ("that one", "blue-ball", None, {"type": "ball", "color": "blue"}),
    ("the blue one, not the red one", None, None, {"color": "red"}),       # the last value named wins
    ("here you go", None, "green-plate", {"type": "plate", "color": "green"}),
    ("let's see", None, "green-plate", {}),                               # an action without deixis shows nothing
])
def test_bag_of_words_rule(text: str, point: str | None, ho: str | None, expected: dict[str, str]) -> None:
    assert realism.bow_referents(text, point, ho, INV) == expected


def test_paper_preset_meets_the_realism_targets(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The acceptance targets of docs/DATA_DICTIONARY.md, "Realism report" (between today's and Map Task's)."""
    raw, tables = tmp_path / "raw", tmp_path / "tables"
    assert main(["synth", "--preset", "paper", "--out", str(raw)]) == 0
    assert main(["parse", str(raw), "--out", str(tables)]) == 0
    capsys.readouterr()
    assert main(["info", "--realism", str(tables), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["word_types"] >= 600 and r["distinct_strings_per_utterance"] >= 0.45
    assert r["share_over_10_words"] >= 0.05 and r["content_da_top10_share"] <= 0.15
    assert r["test_verbatim_in_train"] <= 0.55 and r["test_4grams_in_train"] <= 0.45
    assert 0.65 <= r["tfidf_lr_accuracy"] <= 0.85 and r["prev_da_gain"] >= 0.08
    assert r["bow_gesture_ref_reproduction"] <= 0.85


def test_realism_needs_a_tables_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", "--realism", str(tmp_path)]) == 2
    assert "moves.parquet" in capsys.readouterr().err
