"""Action extractor: lexicon lookups, negation, pointing fusion, corpus-learned words, metrics, CLI."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest
from nltk.stem import SnowballStemmer

import corpus_tools.perception.extractor as extractor_module
from corpus_tools.cli import main
from corpus_tools.corpus.split import session_splits
from corpus_tools.core.config import Inventory
from corpus_tools.core.tables import SCHEMAS, write_df
from corpus_tools.perception.extractor import (
    ActionExtractor,
    Extraction,
    ExtractorConfig,
    Lexicon,
    evaluate,
    extract_moves,
    extract_moves_in_context,
    lemma,
    slot_scores,
    with_intent_gold,
)

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(params=["installed", "snowball"])
def extractor(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> Iterator[ActionExtractor]:
    """The extractor with the lemmatiser found here, and with the Snowball fallback used without WordNet."""
    if request.param == "snowball":
        monkeypatch.setattr(extractor_module, "_lemmatizer", lambda: ("snowball", SnowballStemmer("english").stem))
    lemma.cache_clear()
    yield ActionExtractor(Lexicon.from_inventory(Inventory()))
    lemma.cache_clear()


def test_deictic_resolved_by_pointing_at_an_object(extractor: ActionExtractor) -> None:
    assert extractor.extract("is it that one", point_target="red-cup") == Extraction(
        type="cup", attribute="red", location=None, object="red-cup")


def test_deictic_without_pointing_gives_nothing(extractor: ActionExtractor) -> None:
    assert extractor.extract("is it that one") == Extraction()


@pytest.mark.parametrize(("text", "slot", "value"), [
    ("the blue mug please", "type", "cup"),
    ("I think it's in the cupboard", "location", "cabinet"),
    ("on the rack", "location", "shelf"),
    ("a flask", "type", "bottle"),
])
def test_synonyms(extractor: ActionExtractor, text: str, slot: str, value: str) -> None:
    assert getattr(extractor.extract(text), slot) == value


@pytest.mark.parametrize(("text", "slot", "value"), [
    ("one of the cups", "type", "cup"),
    ("look on the shelves", "location", "shelf"),
    ("the mugs", "type", "cup"),
    ("in one of the cupboards", "location", "cabinet"),
    ("the DISHES", "type", "plate"),
    ("Spoons", "type", "spoon"),
])
def test_plurals_and_case(extractor: ActionExtractor, text: str, slot: str, value: str) -> None:
    assert getattr(extractor.extract(text), slot) == value


def test_lemma_maps_inflections_together() -> None:
    assert lemma("bottles") == lemma("bottle")
    assert lemma("drawers") == lemma("drawer")


def test_disfluent_repair_prefers_last_mention(extractor: ActionExtractor) -> None:
    assert extractor.extract("um the uh red- no the blue mug") == Extraction(
        type="cup", attribute="blue", location=None, object="blue-cup")


def test_negated_mention_is_dropped(extractor: ActionExtractor) -> None:
    assert extractor.extract("no not the red one the blue one").attribute == "blue"
    assert extractor.extract("not the red cup").attribute is None
    assert extractor.extract("it's not in the drawer it's in the cabinet").location == "cabinet"
    assert extractor.extract("isn't it that one?", point_target="green-ball").object == "green-ball"


def test_negated_deictic_ignores_the_pointing(extractor: ActionExtractor) -> None:
    got = extractor.extract("no not that one, the blue one", point_target="red-cup")
    assert (got.type, got.attribute) == (None, "blue")


def test_location_phrase(extractor: ActionExtractor) -> None:
    assert extractor.extract("in the top drawer") == Extraction(location="drawer")


def test_pointing_at_a_location_with_over_there(extractor: ActionExtractor) -> None:
    assert extractor.extract("it's over there", point_target="shelf") == Extraction(location="shelf")


def test_the_one_there_takes_the_pointed_object(extractor: ActionExtractor) -> None:
    assert extractor.extract("the one there", point_target="white-spoon").object == "white-spoon"


def test_no_deictic_no_content_is_empty(extractor: ActionExtractor) -> None:
    assert extractor.extract("okay thank you") == Extraction()
    assert extractor.extract(None) == Extraction()
    assert extractor.extract("") == Extraction()
    assert extractor.extract(float("nan"), float("nan")) == Extraction()  # missing cells of a table


def test_pointing_without_deictic_fills_only_uncontradicted_slots(extractor: ActionExtractor) -> None:
    assert extractor.extract("the cup", point_target="drawer") == Extraction(type="cup", location="drawer")
    assert extractor.extract("the red one", point_target="red-cup").object == "red-cup"
    assert extractor.extract("the ball", point_target="red-cup") == Extraction(type="ball")

@pytest.mark.parametrize(("text", "expected"), [
    ("the cup next to the green bottle", Extraction(type="cup")),
    ("my red mug behind the plates please", Extraction(type="cup", attribute="red", object="red-cup")),
    ("in the drawer under the shelf", Extraction(location="drawer")),
    ("in the cabinet, next to the kettle", Extraction(location="cabinet")),
    ("the blue ball in front of the yellow plate on the shelf",
     Extraction(type="ball", attribute="blue", location="shelf", object="blue-ball")),
])
def test_landmarks_are_not_the_referent(extractor: ActionExtractor, text: str, expected: Extraction) -> None:
    assert extractor.extract(text) == expected


def test_full_stop_inside_a_turn_is_split_off(extractor: ActionExtractor) -> None:
    assert extractor.extract("get me that blue ball. my son brought it").object == "blue-ball"


def test_words_that_contradict_the_pointing_win(extractor: ActionExtractor) -> None:
    """Imprecise pointing: "the red one there" while the finger lands on the blue cup (docs/ANNOTATION.md)."""
    assert extractor.extract("the red one there", point_target="blue-cup") == Extraction(attribute="red")
    assert extractor.extract("that one, the red one", point_target="red-cup").object == "red-cup"


def test_move_without_words_yields_nothing_unless_configured(extractor: ActionExtractor) -> None:
    assert extractor.extract(None, point_target="cabinet") == Extraction()
    ex = ActionExtractor(Lexicon.from_inventory(Inventory(), ExtractorConfig(point_only_moves=True)))
    assert ex.extract(None, point_target="red-cup") == Extraction(type="cup", attribute="red", object="red-cup")


def test_deictic_resolved_by_own_ho_action_without_pointing(extractor: ActionExtractor) -> None:
    assert extractor.extract("it's in here", ho_target="drawer") == Extraction(location="drawer")
    assert extractor.extract("it's in here", point_target="shelf", ho_target="drawer").location == "shelf"
    assert extractor.extract("the cup", ho_target="drawer") == Extraction(type="cup")


def test_pointing_without_deictic_can_be_switched_off() -> None:
    ex = ActionExtractor(Lexicon.from_inventory(Inventory(), ExtractorConfig(point_without_deictic=False)))
    assert ex.extract("the cup", point_target="drawer") == Extraction(type="cup")
    assert ex.extract("that one", point_target="drawer") == Extraction(location="drawer")


def _moves(rows: list[tuple[str, str | None, str | None, str | None]], session: str = "s1") -> pd.DataFrame:
    """A moves table from (text, point_target, ref_type, ref_attribute) rows of ELD."""
    n = len(rows)
    df = pd.DataFrame({
        "session_id": session, "task_id": 0, "move_idx": range(n), "speaker": "ELD",
        "start_s": [float(i) for i in range(n)], "end_s": [i + 0.5 for i in range(n)],
        "text": [r[0] for r in rows], "da": "instruct", "point_target": [r[1] for r in rows],
        "ho_action": None, "ho_target": None, "ref_type": [r[2] for r in rows],
        "ref_attribute": [r[3] for r in rows], "ref_location": None, "ref_object": None,
    })
    df["ref_object"] = [f"{a}-{t}" if a and t else None for t, a in zip(df["ref_type"], df["ref_attribute"])]
    for slot in ("type", "attribute", "location", "object"):   # intent level = move level (all explicit)
        df[f"intent_{slot}"] = df[f"ref_{slot}"]
    return df[[f.name for f in SCHEMAS["moves"]]]


def _learning_corpus() -> pd.DataFrame:
    rows = ([("bring the beaker", None, "cup", None)] * 8 + [("bring the ball", None, "ball", None)] * 8
            + [("get me the plate", None, "plate", None)] * 6 + [("my flagon", None, "cup", None)] * 2)
    return _moves(rows)


def test_corpus_extension_learns_a_precise_frequent_word() -> None:
    base = Lexicon.from_inventory(Inventory())
    lexicon = base.extend_from_moves(_learning_corpus(), ExtractorConfig(min_count=5, min_precision=0.9))
    learned = {e.phrase: (e.slot, e.value, e.count) for e in lexicon.learned}
    assert learned == {"beaker": ("type", "cup", 8)}  # "bring": 50 % cup; "flagon": too rare; "the": stop word
    assert ActionExtractor(lexicon).extract("the red beaker") == Extraction(
        type="cup", attribute="red", object="red-cup")
    assert ActionExtractor(base).extract("the red beaker").type is None


def test_min_precision_controls_learning() -> None:
    lexicon = Lexicon.from_inventory(Inventory()).extend_from_moves(
        _learning_corpus(), ExtractorConfig(min_count=5, min_precision=0.5))
    assert {e.phrase for e in lexicon.learned} == {"beaker", "bring"}


def test_lexicon_round_trips_through_json(tmp_path: Path) -> None:
    lexicon = Lexicon.from_inventory(Inventory()).extend_from_moves(_learning_corpus())
    lexicon.save(tmp_path / "lexicon.json")
    loaded = Lexicon.load(tmp_path / "lexicon.json")
    assert loaded.entries == lexicon.entries
    assert ActionExtractor(loaded).extract("that beaker", "shelf") == Extraction(type="cup", location="shelf")


def test_slot_scores_exact_counts() -> None:
    gold = ["cup", "cup", None, "ball", None, "plate"]
    pred = ["cup", "ball", "cup", None, None, "plate"]
    # tp=2 (rows 0, 5); fp: row 1 (wrong), row 2 (gold null) -> 2; fn: row 1, row 3 -> 2
    got = slot_scores(gold, pred)
    assert (got["tp"], got["fp"], got["fn"]) == (2, 2, 2)
    assert got["precision"] == pytest.approx(0.5)
    assert got["recall"] == pytest.approx(0.5)
    assert got["f1"] == pytest.approx(0.5)


def test_evaluate_on_a_hand_made_frame() -> None:
    df = pd.DataFrame({
        "ref_type": ["cup", "cup", None, "ball"], "pred_type": ["cup", "cup", None, "ball"],
        "ref_attribute": ["red", None, None, "blue"], "pred_attribute": ["red", "red", None, None],
        "ref_location": [None, "drawer", "shelf", None], "pred_location": [None, "drawer", "shelf", None],
        "ref_object": ["red-cup", None, None, "blue-ball"], "pred_object": ["red-cup", "red-cup", None, None],
    })
    got = evaluate(df)
    assert got["slots"]["type"]["f1"] == 1.0
    attr = got["slots"]["attribute"]
    assert (attr["tp"], attr["fp"], attr["fn"]) == (1, 1, 1)
    assert attr["precision"] == pytest.approx(0.5) and attr["recall"] == pytest.approx(0.5)
    # micro: tp = 3 + 1 + 2 + 1 = 7, fp = 0 + 1 + 0 + 1 = 2, fn = 0 + 1 + 0 + 1 = 2
    assert got["micro"]["precision"] == pytest.approx(7 / 9)
    assert got["micro"]["f1"] == pytest.approx(7 / 9)
    assert got["exact_match"] == pytest.approx(2 / 4)


def test_extract_moves_adds_prediction_columns() -> None:
    moves = _moves([("is it that one", "red-cup", "cup", "red"), ("hello", None, None, None)])
    out = extract_moves(moves, ActionExtractor(Lexicon.from_inventory(Inventory())))
    assert out["pred_object"].tolist() == ["red-cup", None]
    assert out["pred_type"].tolist() == ["cup", None]
    assert len(out) == len(moves) and "text" in out


def _cli_corpus() -> pd.DataFrame:
    rows = [("the beaker please", None, "cup", None), ("that one", "blue-ball", "ball", "blue"),
            ("the red mug", None, "cup", "red"), ("okay", None, None, None)] * 3
    return pd.concat([_moves(rows, f"s{i}") for i in range(5)], ignore_index=True)


def test_cli_writes_lexicon_metrics_and_extractions(tmp_path: Path) -> None:
    write_df(_cli_corpus(), "moves", tmp_path / "moves.parquet")
    out = tmp_path / "ext"
    args = ["extract", "--moves", str(tmp_path / "moves.parquet"), "--out", str(out)]
    assert main(args) == 0
    metrics = json.loads((out / "extractor_metrics.json").read_text())
    assert metrics["n_test_sessions"] == 1 and metrics["n_train_sessions"] == 4
    assert metrics["test"]["slots"]["type"]["f1"] == 1.0
    assert metrics["test"]["slots"]["type"]["f1"] > metrics["baseline_inventory_lexicon_test"]["slots"]["type"]["f1"]
    assert [w["phrase"] for w in metrics["learned_words"]] == ["beaker"]
    buckets = metrics["test_confidence_buckets"]
    assert sum(b["share"] for b in buckets) == pytest.approx(1.0) and sum(b["n"] for b in buckets) > 0
    assert "beaker" in {e.phrase for e in Lexicon.load(out / "lexicon.json").learned}
    extractions = pd.read_parquet(out / "extractions.parquet")
    default_split = session_splits([f"s{i}" for i in range(5)])  # what extract uses without --splits
    want = extractions["session_id"].map(dict(zip(default_split["session_id"], default_split["split"])))
    assert extractions["split"].tolist() == want.tolist() and set(want) == {"train", "val", "test"}
    assert pq.read_schema(out / "extractions.parquet").metadata[b"corpus_tools.schema_version"]
    first = (out / "extractor_metrics.json").read_bytes()
    assert main(args) == 0  # rerun replaces the folder, same bytes
    assert (out / "extractor_metrics.json").read_bytes() == first


def test_cli_missing_column_exits_2_without_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "moves.parquet"
    _cli_corpus().drop(columns=["point_target"]).to_parquet(path)
    out = tmp_path / "ext"
    assert main(["extract", "--moves", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "point_target" in err and str(path) in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_cli_missing_file_exits_2(tmp_path: Path) -> None:
    assert main(["extract", "--moves", str(tmp_path / "nope.parquet"), "--out", str(tmp_path / "o")]) == 2


def test_cli_reads_the_session_split(tmp_path: Path) -> None:
    write_df(_cli_corpus(), "moves", tmp_path / "moves.parquet")
    split = pd.DataFrame({"session_id": ["s0", "s1", "s2", "s3", "s4"],
                          "split": ["test", "test", "train", "val", "train"]})
    write_df(split, "session_split", tmp_path / "session_split.parquet")
    out = tmp_path / "ext"
    assert main(["extract", "--moves", str(tmp_path / "moves.parquet"), "--out", str(out), "--no-extractions",
                 "--splits", str(tmp_path / "session_split.parquet")]) == 0
    metrics = json.loads((out / "extractor_metrics.json").read_text())
    assert (metrics["n_train_sessions"], metrics["n_test_sessions"]) == (3, 2)
    assert not (out / "extractions.parquet").exists()
    write_df(split[split.session_id != "s4"], "session_split", tmp_path / "short.parquet")
    assert main(["extract", "--moves", str(tmp_path / "moves.parquet"), "--out", str(tmp_path / "e2"),
                 "--splits", str(tmp_path / "short.parquet")]) == 2


def test_cli_reads_csv_and_refuses_a_foreign_output_folder(tmp_path: Path) -> None:
    _cli_corpus().to_csv(tmp_path / "moves.csv", index=False)
    out = tmp_path / "ext"
    assert main(["extract", "--moves", str(tmp_path / "moves.csv"), "--out", str(out)]) == 0
    assert json.loads((out / "extractor_metrics.json").read_text())["test"]["slots"]["type"]["f1"] == 1.0
    (out / "notes.txt").write_text("mine")
    assert main(["extract", "--moves", str(tmp_path / "moves.csv"), "--out", str(out)]) == 2
    assert (out / "notes.txt").read_text() == "mine"


# ---------------------------------------------------------------- context mode


def _dialogue(rows: list[tuple[str, str | None, str | None, str | None]], task_id: int = 0) -> pd.DataFrame:
    """A moves table of one task from (speaker, text, point_target, ho_target) rows, in time order."""
    n = len(rows)
    return pd.DataFrame({
        "session_id": "s1", "task_id": task_id, "move_idx": range(n), "speaker": [r[0] for r in rows],
        "start_s": [float(i) for i in range(n)], "text": [r[1] for r in rows],
        "point_target": [r[2] for r in rows], "ho_target": [r[3] for r in rows]})


def _in_context(rows: list[tuple[str, str | None, str | None, str | None]]) -> Extraction:
    """The context-mode reading of the last row of a dialogue."""
    out = extract_moves_in_context(_dialogue(rows), ActionExtractor(Lexicon.from_inventory(Inventory())))
    last = out.iloc[-1]
    return Extraction(*(last[f"ctx_{s}"] for s in ("type", "attribute", "location", "object")))


def test_context_resolves_anaphora_to_the_shown_object() -> None:
    rows = [("ELD", "I need a mug", None, None), ("HEL", "this one?", None, "red-cup"), ("ELD", "yes that's it", None, None)]
    assert _in_context(rows) == Extraction(type="cup", attribute="red", object="red-cup")
    assert ActionExtractor(Lexicon.from_inventory(Inventory())).extract("yes that's it") == Extraction()


def test_context_completes_an_elliptic_colour_with_the_speakers_own_type() -> None:
    rows = [("ELD", "the ball please", None, None), ("HEL", "this one?", None, "white-cup"),
            ("ELD", "no, the red one", None, None)]
    assert _in_context(rows) == Extraction(type="ball", attribute="red", object="red-ball")


def test_context_the_other_one_keeps_the_type_not_the_colour() -> None:
    rows = [("HEL", "this one?", None, "blue-plate"), ("ELD", "no, the other one", None, None)]
    assert _in_context(rows) == Extraction(type="plate")


def test_context_a_negated_place_deictic_refers_to_the_opened_place() -> None:
    rows = [("ELD", "it's in the drawer", None, None), ("HEL", "let me look", None, "cabinet"),
            ("ELD", "no, not there", None, None)]
    assert _in_context(rows) == Extraction(location="cabinet")
    rows[-1] = ("ELD", "the drawer, not the cabinet", None, None)   # a negated alternative is not the referent
    assert _in_context(rows) == Extraction(location="drawer")


def test_context_never_overrides_the_words_or_the_own_gesture() -> None:
    rows = [("HEL", "this one?", None, "red-cup"), ("ELD", "no, the blue ball", None, None)]
    assert _in_context(rows) == Extraction(type="ball", attribute="blue", object="blue-ball")
    rows[-1] = ("ELD", "that one", "green-plate", None)
    assert _in_context(rows) == Extraction(type="plate", attribute="green", object="green-plate")


def test_context_starts_empty_at_each_task_and_never_reads_the_goal() -> None:
    """Only the perceived moves feed the context: a task's target (tasks table) is not an input, and a
    new task does not inherit the previous one's referents."""
    first = _dialogue([("HEL", "this one?", None, "red-cup")], task_id=0)
    second = _dialogue([("ELD", "yes that's it", None, None)], task_id=1).assign(start_s=5.0)
    out = extract_moves_in_context(pd.concat([first, second], ignore_index=True),
                                   ActionExtractor(Lexicon.from_inventory(Inventory())))
    assert out.iloc[-1][["ctx_type", "ctx_attribute", "ctx_location"]].isna().all()
    talk = [("HEL", "this one?", None, "red-cup"), ("ELD", "sorry, say that again?", None, None)]
    assert _in_context(talk) == Extraction()   # "that" refers to the talk, not to the cup


def test_old_tables_without_intent_columns_score_against_ref() -> None:
    moves = _moves([("the red mug", None, "cup", "red")]).drop(
        columns=["intent_type", "intent_attribute", "intent_location", "intent_object"])
    filled = with_intent_gold(moves)
    assert filled["intent_object"].tolist() == ["red-cup"] and filled["intent_type"].tolist() == ["cup"]


def test_context_mode_beats_the_move_level_on_intent_gold_of_the_fixture(tmp_path: Path) -> None:
    """On the committed fixture (lexicon from the training sessions), the context mode's micro-F1 against
    the intent-level gold is well above the move-level mode's, and reaches 0.9."""
    tables = tmp_path / "tables"
    assert main(["parse", str(REPO / "data" / "raw" / "fixture"), "--out", str(tables)]) == 0
    out = tmp_path / "ext"
    assert main(["extract", "--moves", str(tables / "moves.parquet"), "--out", str(out)]) == 0
    intent = json.loads((out / "extractor_metrics.json").read_text())["test_intent"]
    scored = pd.read_parquet(out / "extractions.parquet")
    eld = scored[scored["speaker"] == "ELD"]
    everywhere = {m: evaluate(eld, "intent", m)["micro"]["f1"] for m in ("pred", "ctx")}
    assert everywhere["ctx"] >= everywhere["pred"] + 0.1 and everywhere["ctx"] >= 0.9, everywhere
    assert intent["with_context"]["micro"]["f1"] > intent["without_context"]["micro"]["f1"]


def test_evidence_says_what_the_slots_rest_on(extractor: ActionExtractor) -> None:
    def evidence(*args: str | None) -> str:
        return extractor.extract_with_evidence(*args)[1]

    assert evidence("is it that one", "red-cup") == "deictic resolved by gesture"
    assert evidence("the red cup") == "agreeing cues"
    assert evidence("the cup") == "one cue"
    assert evidence("the cup, um, the ball") == "conflicting cues"
    assert evidence("okay") == "no referent"
    assert extractor.extract_with_evidence("the red cup")[0] == extractor.extract("the red cup")
