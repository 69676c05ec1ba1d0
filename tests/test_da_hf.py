"""The DA model folder as Hugging Face tools use it: `pipeline("text-classification")` on raw text
agrees with predict-da (the normaliser lives in the tokenizer), the model card, train-da's
tables read through `datasets.load_dataset`, and its tokenisation cached by fingerprint."""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

import datasets
import numpy as np
import pandas as pd
import pytest
from transformers import AlbertTokenizer, AutoTokenizer, pipeline

from corpus_tools.cli import main
from corpus_tools.core.tables import staged_dir
from corpus_tools.perception.classifier import DAClassifier
from corpus_tools.perception.hf_data import TOKENS_DIR, cache_dir, read_text_table
from corpus_tools.perception.model_card import CARD_FILE
from corpus_tools.perception.textnorm import NORM_FILE, TextNormaliser, normalise
from corpus_tools.perception.train_da import prepare_table

REPO = Path(__file__).resolve().parents[1]
FIXTURE_RAW = REPO / "data" / "raw" / "fixture"
#: Hand-written utterances in the styles a recogniser or transcriber gives (punctuation, case,
#: fillers, backchannel spellings, fragments, repeats, "ok"/"okay", odd characters), with their style.
HIDDEN = REPO / "tests" / "data" / "hidden_style_utterances.csv"
EPOCHS = "8"


@pytest.fixture(scope="module")
def fixture_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """parse -> split -> train-da on the fixture corpus (no augmentation: brief), in the CLI's way."""
    tmp = tmp_path_factory.mktemp("hf")
    assert main(["parse", str(FIXTURE_RAW), "--out", str(tmp / "proc")]) == 0
    assert main(["split", "--data", str(tmp / "proc" / "da_examples.parquet"), "--out", str(tmp / "split")]) == 0
    assert main(["train-da", "--data", str(tmp / "split" / "split.parquet"), "--out", str(tmp / "da"),
                 "--epochs", EPOCHS]) == 0
    return tmp


def test_pipeline_on_raw_text_equals_predict_da(fixture_run: Path) -> None:
    folder = fixture_run / "da"
    texts = pd.read_csv(HIDDEN, keep_default_na=False)["text"].tolist()
    assert main(["predict-da", str(folder), "--input", str(HIDDEN), "--out", str(fixture_run / "pred.parquet")]) == 0
    ours = pd.read_parquet(fixture_run / "pred.parquet")["pred_label"].tolist()
    theirs = [r["label"] for r in pipeline("text-classification", model=str(folder))(texts, truncation=True)]
    agree = float(np.mean(np.asarray(ours) == np.asarray(theirs)))
    assert len(texts) == 200 and agree >= 0.99, agree
    tokenizer = AutoTokenizer.from_pretrained(folder)   # the tokenizer normalises: no Python pass needed
    assert tokenizer.backend_tokenizer.normalizer.normalize_str("Um, OK!  the the Cup-") == "okay the"
    assert [tokenizer(t)["input_ids"] for t in texts] == [tokenizer(normalise(t))["input_ids"] for t in texts]
    assert not (folder / NORM_FILE).exists()


def test_model_card_is_generated_from_the_metrics(fixture_run: Path, tmp_path: Path) -> None:
    folder = fixture_run / "da"
    card = (folder / CARD_FILE).read_text(encoding="utf-8")
    metrics = json.loads((folder / "metrics.json").read_text(encoding="utf-8"))
    assert card.startswith("---\nlibrary_name: transformers\npipeline_tag: text-classification\n")
    assert metrics["provenance"].startswith("synthetic: corpus-tools") and "**Synthetic**" in card
    assert all(f"`{label}`" in card for label in metrics["labels"])
    figures = [metrics["accuracy"], metrics["macro_f1"], metrics["baseline"]["accuracy"],
               metrics["baseline"]["macro_f1"], metrics["majority_class"]["accuracy"]]
    assert all(f"{x:.3f}" in card for x in figures)
    assert f"{metrics['n_train']} training" in card and f"{metrics['n_test']} test" in card
    assert metrics["split_protocol"] in card and metrics["data"] in card
    # a table that records no provenance (here a CSV) is said to be of unknown provenance
    table = pd.read_parquet(fixture_run / "split" / "split.parquet")
    table.to_csv(tmp_path / "t.csv", index=False)
    assert main(["train-da", "--data", str(tmp_path / "t.csv"), "--out", str(tmp_path / "m"), "--epochs", "1"]) == 0
    card = (tmp_path / "m" / CARD_FILE).read_text(encoding="utf-8")
    assert "Unknown provenance" in card and "ynthetic" not in card


def test_second_run_reads_the_tokens_from_the_cache(fixture_run: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(datasets.config, "HF_DATASETS_CACHE", str(tmp_path / "cache"))
    data = fixture_run / "split" / "split.parquet"
    caplog.set_level(logging.INFO, logger="corpus_tools")
    logs = []
    for run in ("a", "b"):
        caplog.clear()
        assert main(["train-da", "--data", str(data), "--out", str(tmp_path / run), "--epochs", "1",
                     "--seed", "3"]) == 0
        logs.append([r.getMessage() for r in caplog.records if "split:" in r.getMessage()])
    assert [m.startswith(("train split: tokenised", "val split: tokenised")) for m in logs[0]] == [True, True]
    assert all("tokenisation skipped" in m for m in logs[1]) and len(logs[1]) == 2
    assert (tmp_path / "a" / "model.safetensors").read_bytes() == (tmp_path / "b" / "model.safetensors").read_bytes()
    assert len(list((tmp_path / "cache" / TOKENS_DIR).glob("tokens-*.arrow"))) == 2   # train and val
    assert not any(p.suffix == ".arrow" for p in (tmp_path / "a").rglob("*"))


def test_csv_parquet_and_json_tables_read_alike(fixture_run: Path, tmp_path: Path) -> None:
    table = pd.read_parquet(fixture_run / "split" / "split.parquet")[["text", "label", "split", "augmented"]]
    table.to_csv(tmp_path / "t.csv", index=False)
    table.to_parquet(tmp_path / "t.parquet")
    table.to_json(tmp_path / "t.json", orient="records")
    table.to_json(tmp_path / "t.jsonl", orient="records", lines=True)
    prepared = [prepare_table(read_text_table(tmp_path / f"t.{ext}"), ext) for ext in ("csv", "parquet", "json",
                                                                                      "jsonl")]
    for other in prepared[1:]:
        pd.testing.assert_frame_equal(other, prepared[0], check_dtype=False)
    assert {"csv", "parquet", "json"} <= {p.name for p in cache_dir().iterdir()}   # load_dataset's copies
    assert main(["train-da", "--data", str(tmp_path / "t.jsonl"), "--out", str(tmp_path / "m"), "--epochs", "1"]) == 0
    assert DAClassifier.load(tmp_path / "m").labels == tuple(sorted(table["label"].unique()))


def test_folder_with_textnorm_json_still_loads(fixture_run: Path, tmp_path: Path) -> None:
    """A folder as train-da wrote it before the normaliser moved into the tokenizer: an
    AlbertTokenizer (which rebuilds its own normaliser) and the settings in textnorm.json."""
    new = fixture_run / "da"
    legacy = tmp_path / "legacy"
    with staged_dir(legacy, "train-da") as tmp:
        for item in new.iterdir():
            if item.is_file() and not item.name.startswith(".") and not item.name.startswith("tokenizer"):
                shutil.copy(item, tmp / item.name)
        AlbertTokenizer.from_pretrained(new).save_pretrained(tmp)
        TextNormaliser().save(tmp)
    assert json.loads((legacy / "tokenizer_config.json").read_text())["tokenizer_class"] == "AlbertTokenizer"
    texts = pd.read_csv(HIDDEN, keep_default_na=False)["text"].tolist()
    np.testing.assert_allclose(DAClassifier.load(legacy).predict_proba(texts),
                               DAClassifier.load(new).predict_proba(texts), atol=1e-6)
