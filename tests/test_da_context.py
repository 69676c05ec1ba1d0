"""Context-aware DA classification: the previous turn as a second input segment (train-da --dialogue-col)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from transformers import pipeline

from corpus_tools.cli import main
from corpus_tools.core.errors import InputError
from corpus_tools.perception.classifier import DAClassifier, context_strings, segment_ids

#: The same word "okay" is a reply-y after a question and an acknowledge after a statement.
PROMPTS = {"is it this one": "query-yn", "do you see the red cup": "query-yn", "is it in the drawer": "query-yn",
           "let me look in the drawer": "explain", "i will check the shelf": "explain",
           "here is the blue ball": "explain"}
ANSWER = {"query-yn": "reply-y", "explain": "acknowledge"}


def _dialogues(n: int, seed: int) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    prompts = list(PROMPTS)
    for d in range(n):
        for turn in range(3):
            prompt = prompts[int(rng.integers(len(prompts)))]
            rows += [(f"d{d}", 2 * turn, "HEL", prompt, PROMPTS[prompt]),
                     (f"d{d}", 2 * turn + 1, "ELD", "okay", ANSWER[PROMPTS[prompt]])]
    return pd.DataFrame(rows, columns=["dialogue", "turn", "speaker", "text", "label"])


def test_segment_ids_mark_everything_after_the_first_separator() -> None:
    cls, sep, pad = 2, 3, 0
    ids = torch.tensor([[cls, 7, 8, sep, 9, sep, pad], [cls, 7, sep, 9, 9, 9, sep]])
    assert segment_ids(ids, sep).tolist() == [[0, 0, 0, 0, 1, 1, 1], [0, 0, 0, 1, 1, 1, 1]]


def test_context_strings_follow_the_order_within_each_dialogue() -> None:
    df = pd.DataFrame({"d": ["a", "a", "b", "a"], "t": [2, 0, 0, 1], "s": ["X", "X", "Y", "Y"],
                       "text": ["third", "first", "only", None]})
    # "third" follows "first" (the row without text is skipped); a dialogue's first turn has no context
    assert context_strings(df, "d", "t").tolist() == ["first", "start", "start", "start"]
    assert context_strings(df, "d", "t", speaker_col="s").tolist()[0] == "same first"
    df["act"] = ["explain", "query-yn", "ready", None]
    assert context_strings(df, "d", "t", label_col="act").tolist()[0] == "queryyn first"
    with pytest.raises(InputError, match="missing context column"):
        context_strings(df, "dialogue", "t")


def test_context_model_beats_the_utterance_only_model(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    table, config = tmp_path / "turns.csv", tmp_path / "fast.yaml"
    _dialogues(100, 0).to_csv(table, index=False)
    # from scratch, small batches need a small lr: at 3e-3 (or 6 epochs) 1 to 2 of 3 seeds never learn to
    # read the previous turn, with or without segment ids; 20 epochs at 5e-4 learnt it on all 3
    config.write_text("train_da:\n  epochs: 20\n  batch_size: 16\n  lr: 0.0005\n  patience: 0\n")
    common = ["train-da", "--data", str(table), "--config", str(config), "--seed", "0"]
    assert main(common + ["--out", str(tmp_path / "ctx"), "--dialogue-col", "dialogue", "--order-col", "turn",
                          "--speaker-col", "speaker"]) == 0
    ctx = json.loads((tmp_path / "ctx" / "metrics.json").read_text())
    assert ctx["context"] == {"dialogue_col": "dialogue", "order_col": "turn", "speaker_col": "speaker",
                              "label_col": None, "segment_ids": True}
    # the utterance-only model on the same rows and the same (by-dialogue) test split
    split = pd.read_csv(table).assign(split=_split_of(tmp_path / "ctx", table))
    split.to_csv(tmp_path / "split.csv", index=False)
    assert main(["train-da", "--data", str(tmp_path / "split.csv"), "--config", str(config), "--seed", "0",
                 "--out", str(tmp_path / "alone")]) == 0
    alone = json.loads((tmp_path / "alone" / "metrics.json").read_text())
    assert alone["context"] is None and ctx["n_test"] == alone["n_test"]
    assert alone["accuracy"] <= 0.8                      # "okay" alone is a coin flip
    assert ctx["accuracy"] >= alone["accuracy"] + 0.15, (ctx["accuracy"], alone["accuracy"])

    clf = DAClassifier.load(tmp_path / "ctx")
    assert clf.predict(["okay", "okay"], ["other is it this one", "other let me look in the drawer"]) == [
        "reply-y", "acknowledge"]
    with pytest.raises(ValueError):
        DAClassifier.load(tmp_path / "alone").predict(["okay"], ["other is it this one"])
    # transformers' own pipeline on the folder: the tokenizer marks the second segment itself
    pairs = [{"text": "Okay.", "text_pair": "other Is it this one?"},
             {"text": "okay", "text_pair": "other let me look in the drawer"}]
    assert [r["label"] for r in pipeline("text-classification", model=str(tmp_path / "ctx"))(pairs)] == [
        "reply-y", "acknowledge"]
    # the previous turn reaches the model as token type 1; a folder written before segment ids
    # (no "segment_ids" in context.json) is read without them
    pair = (["okay"], ["other is it this one"])
    with_types = clf.predict_proba(*pair)
    clf.context = {k: v for k, v in clf.context.items() if k != "segment_ids"}
    clf._cache.clear()
    assert not np.allclose(with_types, clf.predict_proba(*pair))
    out = tmp_path / "pred.csv"
    capsys.readouterr()
    assert main(["predict-da", str(tmp_path / "ctx"), "--input", str(table), "--out", str(out)]) == 0
    pred = pd.read_csv(out)
    assert (pred["pred_label"] == pred["label"]).mean() >= 0.9   # contexts derived from the input's columns


def _split_of(model_dir: Path, table: Path) -> list[str]:
    """The split the context run made (by dialogue), rebuilt with the same function and seed."""
    from corpus_tools.perception.train_da import prepare_table

    ctx = {"dialogue_col": "dialogue", "order_col": "turn", "speaker_col": "speaker"}
    assert (model_dir / "context.json").is_file()
    return prepare_table(pd.read_csv(table), table, context=ctx)["split"].tolist()


def test_context_options_go_together(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    table = tmp_path / "turns.csv"
    _dialogues(5, 1).to_csv(table, index=False)
    assert main(["train-da", "--data", str(table), "--out", str(tmp_path / "m"), "--dialogue-col", "dialogue"]) == 2
    assert "--order-col" in capsys.readouterr().err
    assert main(["train-da", "--data", str(table), "--out", str(tmp_path / "m"), "--dialogue-col", "dialogue",
                 "--order-col", "nope"]) == 2
    assert "nope" in capsys.readouterr().err and not (tmp_path / "m").exists()
