"""How much a parsed corpus reads like people: lexical variety, overlap between splits, context dependence.

Computed on the `moves` table of a `corpus-tools parse` output folder (`corpus-tools info
--realism TABLES_DIR`), its sessions split 80/20 by a seeded permutation of their ids; the TF-IDF
measures use `corpus_tools.perception.train_da.fit_baseline`. The measures, their definitions and
reference values: docs/DATA_DICTIONARY.md, "Realism report".
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd
from sklearn.compose import ColumnTransformer
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import OneHotEncoder

from corpus_tools.core.config import Inventory
from corpus_tools.core.errors import InputError
from corpus_tools.corpus.realism import lexical_measures, tokens, utterance_frame
from corpus_tools.perception.train_da import baseline_classifier, baseline_features, fit_baseline

DEICTIC = frozenset({"this", "that", "these", "those", "here", "there"})
TEST_SHARE = 0.2
SPLIT_SEED = 0
BASELINE_C = 10.0


def load_utterances(tables_dir: str | Path) -> pd.DataFrame:
    """The utterances of `tables_dir/moves.parquet` in dialogue order, with `prev_da` (same session)."""
    path = Path(tables_dir) / "moves.parquet"
    if not path.is_file():
        raise InputError(path, "not found: --realism needs the folder `corpus-tools parse` wrote")
    moves = pd.read_parquet(path)
    utts = moves[moves["text"].notna() & moves["da"].notna()].sort_values(
        ["session_id", "start_s", "task_id", "move_idx"], kind="stable").reset_index(drop=True)
    if utts.empty:
        raise InputError(path, "has no DA-labelled utterances")
    utts["norm"] = utterance_frame(utts["text"].tolist(), utts["da"].tolist())["norm"].to_numpy()
    utts["prev_da"] = utts.groupby("session_id")["da"].shift(1).fillna("<start>")
    return utts


def split_sessions(session_ids: pd.Series, test_share: float = TEST_SHARE, seed: int = SPLIT_SEED) -> set[str]:
    """The test sessions: a seeded permutation of the sorted ids, its first `test_share`."""
    ids = sorted(set(session_ids))
    order = np.random.default_rng(seed).permutation(len(ids))
    n_test = max(1, round(test_share * len(ids))) if len(ids) > 1 else 0
    return {ids[i] for i in order[:n_test]}


def _ngrams(words: list[str], n: int = 4) -> list[tuple[str, ...]]:
    return [tuple(words[i:i + n]) for i in range(len(words) - n + 1)]


def overlap_measures(train: pd.DataFrame, test: pd.DataFrame) -> dict[str, float]:
    """How much of the test split the training split already contains (strings and word 4-grams)."""
    seen = set(train["norm"])
    train_grams = {g for s in train["norm"] for g in _ngrams(s.split())}
    test_grams = [g for s in test["norm"] for g in _ngrams(s.split())]
    distinct = set(test_grams)
    return {
        "test_verbatim_in_train": float(test["norm"].isin(seen).mean()),
        "test_4grams_in_train": float(np.mean([g in train_grams for g in test_grams])) if test_grams else 0.0,
        "test_4gram_types_in_train": len(distinct & train_grams) / len(distinct) if distinct else 0.0,
    }


def context_measures(train: pd.DataFrame, test: pd.DataFrame) -> dict[str, float]:
    """TF-IDF + LR accuracy on the utterance alone and with the previous act as a one-hot feature."""
    alone = fit_baseline(train["text"].tolist(), train["da"].tolist(), BASELINE_C)
    acc_alone = float(np.mean(alone.predict(test["text"]) == test["da"].to_numpy()))
    features = ColumnTransformer([("text", baseline_features(), "text"),
                                  ("prev", OneHotEncoder(handle_unknown="ignore"), ["prev_da"])])
    with_prev = make_pipeline(features, baseline_classifier(BASELINE_C))
    with_prev.fit(train[["text", "prev_da"]], train["da"])
    acc_prev = float(np.mean(with_prev.predict(test[["text", "prev_da"]]) == test["da"].to_numpy()))
    return {"tfidf_lr_accuracy": acc_alone, "tfidf_lr_prev_da_accuracy": acc_prev,
            "prev_da_gain": acc_prev - acc_alone}


def bow_referents(text: str, point: str | None, ho_target: str | None, inv: Inventory) -> dict[str, str]:
    """The bag-of-words + own-gesture reading of one utterance's referents (type, color, location)."""
    words = tokens(text)
    joined = f" {' '.join(words)} "
    found: dict[str, tuple[int, str]] = {}
    for slot, values in (("type", inv.types), ("color", inv.attributes), ("location", inv.locations)):
        for value in values:
            for form in (value, *inv.synonyms.get(value, ())):
                pos = joined.rfind(f" {' '.join(tokens(form))} ")
                if pos >= 0 and pos >= found.get(slot, (-1, ""))[0]:
                    found[slot] = (pos, value)
    refs = {slot: value for slot, (_, value) in found.items()}
    gesture = point if isinstance(point, str) else (
        ho_target if isinstance(ho_target, str) and DEICTIC.intersection(words) else None)
    if gesture is not None:
        split = inv.split_object(gesture)
        shown = {"color": split[0], "type": split[1]} if split else (
            {"location": gesture} if gesture in inv.locations else {})
        for slot, value in shown.items():
            refs.setdefault(slot, value)
    return refs


def referent_measures(utts: pd.DataFrame, inv: Inventory) -> dict[str, Any]:
    """Share of referring utterances whose annotated (type, colour, location) the bag-of-words rule
    reproduces, against the intent-level gold when the table has it (else the move level)."""
    level = "intent" if {"intent_type", "intent_attribute", "intent_location"} <= set(utts.columns) else "ref"
    cols = {"type": f"{level}_type", "color": f"{level}_attribute", "location": f"{level}_location"}
    referring = utts[utts[list(cols.values())].notna().any(axis=1)]
    if referring.empty:
        return {"referring_utterances": 0, "bow_gesture_ref_reproduction": None, "bow_gesture_ref_gold": level}
    hits = 0
    for row in referring[["text", "point_target", "ho_target", *cols.values()]].itertuples(index=False):
        gold = {k: v for k, v in zip(cols, row[3:]) if isinstance(v, str)}
        hits += bow_referents(row[0], row[1], row[2], inv) == gold
    return {"referring_utterances": len(referring), "bow_gesture_ref_reproduction": hits / len(referring),
            "bow_gesture_ref_gold": level}


def realism_report(tables_dir: str | Path, inventory: Inventory | None = None) -> dict[str, Any]:
    """Every measure of docs/ARCHITECTURE.md, "info, realism, timings" for one parsed corpus, as a JSON-ready dict."""
    utts = load_utterances(tables_dir)
    test_ids = split_sessions(utts["session_id"])
    is_test = utts["session_id"].isin(test_ids)
    train, test = utts[~is_test], utts[is_test]
    report: dict[str, Any] = {"tables": str(tables_dir), "n_sessions": int(utts["session_id"].nunique()),
                              "n_test_sessions": len(test_ids), **lexical_measures(utts)}
    if len(test) and train["da"].nunique() > 1:
        report.update(overlap_measures(train, test))
        report.update(context_measures(train, test))
    report.update(referent_measures(utts, inventory or Inventory()))
    return report


def format_realism(report: Mapping[str, Any]) -> str:
    """Readable lines for a `realism_report`."""
    lines = [f"{report['tables']}: {report['n_utterances']:,} utterances in {report['n_sessions']} sessions "
             f"({report['n_test_sessions']} test sessions)"]
    for key, value in report.items():
        if key in ("tables", "n_utterances", "n_sessions", "n_test_sessions"):
            continue
        if isinstance(value, dict):
            value = ", ".join(f"{k} {v:.3f}" for k, v in value.items())
        elif isinstance(value, float):
            value = f"{value:.3f}"
        lines.append(f"  {key}: {value}")
    return "\n".join(lines)
