"""train-da (tiny ALBERT + SentencePiece), text normalisation, bad input, DAClassifier / predict-da, ASR-like text."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import sentencepiece as spm
import torch
from hypothesis import given
from hypothesis import strategies as st
from transformers import AlbertTokenizer

from corpus_tools.cli import main
from corpus_tools.core.config import CorpusConfig
from corpus_tools.core.errors import InputError
from corpus_tools.corpus.parse import parse_corpus
from corpus_tools.corpus.split import split_examples
from corpus_tools.perception.augment import AugmentConfig, augment_examples
from corpus_tools.perception.classifier import DAClassifier
from corpus_tools.perception.model_card import CARD_FILE
from corpus_tools.perception.textnorm import (
    NORM_FILE,
    NORM_KEY,
    TextNormaliser,
    TextNormConfig,
    normalise,
)
from corpus_tools.perception.train_da import (
    DATrainConfig,
    TrainResult,
    bucketed_batches,
    encode,
    prepare_table,
    train_da,
    train_sentencepiece,
)

REPO = Path(__file__).resolve().parents[1]
ASR_CSV = REPO / "tests" / "data" / "asr_like_utterances.csv"
FIXTURE_RAW = REPO / "data" / "raw" / "fixture"
FAST = DATrainConfig(epochs=12, batch_size=16, patience=0, eval_batch_size=128)

KEYWORDS = {
    "instruct": ["open the {loc}", "give me the {obj}", "get the {obj} please"],
    "query-w": ["where is the {obj}", "which {obj} is it", "what colour is the {obj}"],
    "reply-y": ["yes", "yeah that one", "yes the {obj}"],
    "reply-n": ["no", "no not that", "nope not the {obj}"],
    "explain": ["i need the {obj}", "i think it is in the {loc}", "i want the {obj}"],
    "acknowledge": ["okay", "alright then", "mhm okay"],
}
OBJECTS = ("red cup", "blue ball", "green bottle", "white plate")
LOCATIONS = ("drawer", "shelf", "cabinet")
FILLERS = ("um", "uh", "well", "so", "and", "hmm")


def synthetic_table(n: int = 360, seed: int = 0, noise: float = 0.05) -> pd.DataFrame:
    """Six labels with their own keyword patterns, filler words and a few random labels."""
    rng = np.random.default_rng(seed)
    labels = list(KEYWORDS)
    rows = []
    for i in range(n):
        label = labels[i % len(labels)]
        text = rng.choice(KEYWORDS[label]).format(obj=rng.choice(OBJECTS), loc=rng.choice(LOCATIONS))
        if rng.random() < 0.5:
            text = f"{rng.choice(FILLERS)} {text}"
        if rng.random() < noise:
            label = labels[rng.integers(len(labels))]
        rows.append({"text": text, "label": label})
    return pd.DataFrame(rows)


def write_config(path: Path, cfg: DATrainConfig) -> Path:
    import yaml

    fields = {k: v for k, v in dataclasses.asdict(cfg).items() if k in ("epochs", "batch_size", "patience")}
    path.write_text(yaml.safe_dump({"train_da": fields}), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """One train-da run through the CLI on a CSV without a split column."""
    tmp = tmp_path_factory.mktemp("train_da")
    synthetic_table().to_csv(tmp / "table.csv", index=False)
    cfg_path = write_config(tmp / "cfg.yaml", FAST)
    assert main(["train-da", "--data", str(tmp / "table.csv"), "--out", str(tmp / "model"),
                 "--config", str(cfg_path), "--seed", "0"]) == 0
    return tmp / "model"


def test_learns_beyond_the_majority_class(trained) -> None:
    metrics = json.loads((trained / "metrics.json").read_text())
    table = synthetic_table()
    majority = table["label"].value_counts(normalize=True).max()
    assert metrics["accuracy"] >= majority + 0.4
    assert metrics["macro_f1"] > 0.6
    assert metrics["n_train"] + metrics["n_val"] + metrics["n_test"] == len(table)
    assert metrics["n_test"] == pytest.approx(0.1 * len(table), abs=2)


def test_output_folder(trained) -> None:
    names = {p.name for p in trained.iterdir()}
    assert {"model.safetensors", "config.json", "tokenizer.json", "metrics.json", "baseline.json",
            "confusion_matrix.png", CARD_FILE} <= names
    assert NORM_FILE not in names   # the normaliser is in tokenizer.json
    assert not any(n.endswith((".bin", ".pt", ".pkl")) for n in names)
    config = json.loads((trained / "config.json").read_text())
    assert sorted(config["label2id"]) == sorted(KEYWORDS)
    assert {config["id2label"][str(i)]: i for i in range(6)} == config["label2id"]
    metrics = json.loads((trained / "metrics.json").read_text())
    baseline = json.loads((trained / "baseline.json").read_text())
    assert metrics["baseline"] == {"accuracy": baseline["accuracy"], "macro_f1": baseline["macro_f1"]}
    cm = metrics["confusion_matrix"]
    assert cm["labels"] == metrics["labels"] and np.sum(cm["matrix"]) == metrics["n_test"]
    assert set(metrics["per_class"]) == set(KEYWORDS)
    assert (trained / "confusion_matrix.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in trained.parent.iterdir() if p.name.startswith(".")]


def test_tokenizer_length_equals_sentencepiece_pieces(tmp_path, trained) -> None:
    tok = train_sentencepiece(synthetic_table()["text"].tolist(), tmp_path, vocab_size=5000)
    n_pieces = spm.SentencePieceProcessor(model_file=str(tmp_path / "spiece.model")).get_piece_size()
    assert len(tok) == n_pieces < 5000  # hard_vocab_limit=False: the corpus supports fewer
    assert tok.unk_token_id not in tok("where is the red cup")["input_ids"]
    saved = AlbertTokenizer.from_pretrained(trained)
    saved_pieces = spm.SentencePieceProcessor(model_file=str(trained / "spiece.model")).get_piece_size()
    assert len(saved) == saved_pieces


def test_round_trip_and_determinism(tmp_path) -> None:
    table = prepare_table(synthetic_table(120, seed=1), "synthetic")
    cfg = dataclasses.replace(FAST, epochs=2)
    first = train_da(table, tmp_path / "a", cfg)
    again = train_da(table, tmp_path / "b", cfg)
    texts = synthetic_table(50, seed=9)["text"].tolist()
    loaded = DAClassifier.load(tmp_path / "a")
    assert loaded.labels == first.classifier.labels
    np.testing.assert_array_equal(loaded.predict_proba(texts), first.classifier.predict_proba(texts))
    np.testing.assert_array_equal(again.classifier.predict_proba(texts), first.classifier.predict_proba(texts))
    assert first.metrics["history"] == again.metrics["history"]
    raw = train_da(table, tmp_path / "raw", dataclasses.replace(cfg, normalise=False))
    assert not (tmp_path / "raw" / NORM_FILE).exists() and not raw.metrics["normalised"]
    assert raw.normaliser is None and first.normaliser is not None
    assert DAClassifier.load(tmp_path / "raw").tokenizer.backend_tokenizer.normalizer.normalize_str("Um, OK.") == "um, ok."


def test_length_bucketed_batches_cover_every_row_once_with_little_padding() -> None:
    lengths = torch.from_numpy(np.random.default_rng(0).geometric(0.15, size=2000).clip(3, 64))
    batches = bucketed_batches(lengths, 32, 10, torch.Generator().manual_seed(0))
    rows = torch.cat(batches)
    assert sorted(rows.tolist()) == list(range(2000)) and max(len(b) for b in batches) == 32
    padded = sum(int(lengths[b].max()) * len(b) for b in batches)
    shuffled = torch.randperm(2000, generator=torch.Generator().manual_seed(0)).split(32)
    random_padded = sum(int(lengths[b].max()) * len(b) for b in shuffled)
    assert padded < 0.5 * random_padded and padded < 1.5 * int(lengths.sum())
    again = bucketed_batches(lengths, 32, 10, torch.Generator().manual_seed(0))
    assert all(torch.equal(a, b) for a, b in zip(batches, again))
    # fewer rows than two windows: random batches (each batch one slice of the shuffled rows)
    small = bucketed_batches(lengths[:500], 32, 10, torch.Generator().manual_seed(1))
    order = torch.randperm(500, generator=torch.Generator().manual_seed(1)).split(32)
    assert sorted(sorted(b.tolist()) for b in small) == sorted(sorted(b.tolist()) for b in order)


def test_encoded_batches_are_padded_to_their_longest_row(tmp_path) -> None:
    table = synthetic_table(60)
    tok = train_sentencepiece(table["text"].tolist(), tmp_path, vocab_size=200)
    enc = encode(table, tok, {lab: i for i, lab in enumerate(sorted(KEYWORDS))}, max_length=64)
    idx = torch.tensor([0, 5, 7])
    batch = enc.batch(idx)
    assert batch["input_ids"].shape[1] == int(enc.lengths[idx].max())
    assert batch["attention_mask"].sum(dim=1).tolist() == enc.lengths[idx].tolist()
    for row, i in enumerate(idx.tolist()):
        assert batch["input_ids"][row, :int(enc.lengths[i])].tolist() == tok(table["text"][i])["input_ids"]


def test_step_budget_and_validation_every_n_steps(tmp_path) -> None:
    table = prepare_table(synthetic_table(360), "synthetic")
    result = train_da(table, tmp_path / "m", dataclasses.replace(FAST, max_steps=25, eval_every=10))
    m = result.metrics
    # about 288 training rows in batches of 16: 18 steps an epoch; the budget stops at step 25, in epoch 2
    per_epoch = -(-m["n_train"] // 16)
    assert (m["steps"], m["epochs"]) == (25, 2) and m["config"]["max_steps"] == 25
    assert [h["step"] for h in m["history"]] == [10, 20, 25]   # every 10 steps and after the last
    assert m["best_step"] in (10, 20, 25) and m["best_epoch"] == -(-m["best_step"] // per_epoch)
    assert m["history"][-1]["epoch"] == 2


# ---------------------------------------------------------------- normalisation

@pytest.mark.parametrize(("text", "expected"), [
    ("Um, I need the uh, the red cup.", "i need the red cup"),
    ("Uh huh", "mhm"),
    ("uh-huh, okay", "mhm okay"),
    ("Mm-hmm.", "mhm"),
    ("y- you mean this one?", "you mean this one"),
    ("I need you to find uh the green- the blue ball, it's on the shelf",
     "i need you to find the blue ball its on the shelf"),
    ("That's it, THANKS!", "thats it thanks"),
    ("you mean mean this shelf?", "you mean this shelf"),
    ("What colour is it? OK.", "what color is it okay"),
    ("hmm, oh, here?", "hmm oh here"),
    ("um.", ""),
])
def test_normalise(text: str, expected: str) -> None:
    assert normalise(text) == expected


@given(st.lists(st.sampled_from(list("ab '-,.?!") + ["uh", " um ", "Uh-huh", "the ", "OK"]), max_size=30).map("".join))
def test_normalise_is_idempotent_and_clean(text: str) -> None:
    once = normalise(text)
    assert normalise(once) == once
    assert not set(once) & set(",.?!'-") and once == once.lower() and "  " not in once


def test_normaliser_settings_round_trip_and_bad_files(tmp_path) -> None:
    custom = TextNormaliser(TextNormConfig(fillers=("uh",), collapse_repeats=False))
    custom.save(tmp_path)
    loaded = TextNormaliser.load(tmp_path)
    assert loaded.config == custom.config and loaded("Um, the the cup") == "um the the cup"
    assert TextNormaliser.load(tmp_path / "missing") is None
    chained = f'{{"{NORM_KEY}": {{"variants": {{"ok": "okay", "okay": "fine"}}}}}}'   # one pass maps ok -> okay
    for bad in ('{"other": {}}', f'{{"{NORM_KEY}": {{"shout": true}}}}', f'{{"{NORM_KEY}": 3}}', "not json", chained):
        (tmp_path / NORM_FILE).write_text(bad, encoding="utf-8")
        with pytest.raises(InputError, match=NORM_FILE):
            TextNormaliser.load(tmp_path)


def test_predict_cache_and_batches(trained) -> None:
    cached = DAClassifier.load(trained, batch_size=4, cache_size=8)
    plain = DAClassifier.load(trained, batch_size=64, cache_size=0)
    texts = synthetic_table(30, seed=3)["text"].tolist()
    np.testing.assert_allclose(cached.predict_proba(texts + texts), plain.predict_proba(texts + texts), atol=1e-6)
    assert len(cached._cache) == 8
    assert cached.predict(["where is the red cup", "open the drawer"]) == ["query-w", "instruct"]
    assert cached.predict_proba([]).shape == (0, 6)


def test_predict_normalises_in_the_tokenizer(trained, tmp_path, capsys) -> None:
    clf = DAClassifier.load(trained, cache_size=0)
    assert json.loads((trained / "metrics.json").read_text())["normalised"] and not (trained / NORM_FILE).exists()
    assert clf.tokenizer.backend_tokenizer.normalizer.normalize_str("Uh-huh, OK.") == normalise("Uh-huh, OK.")
    np.testing.assert_array_equal(clf.predict_proba(["Where is the, uh, RED cup?", "Um, yes."]),
                                  clf.predict_proba(["where is the red cup", "yes"]))
    broken = tmp_path / "broken"
    broken.mkdir()
    for item in trained.iterdir():
        (broken / item.name).write_bytes(item.read_bytes())
    (broken / NORM_FILE).write_text("{}", encoding="utf-8")
    assert main(["predict-da", str(broken), "okay"]) == 2
    assert NORM_FILE in capsys.readouterr().err


def test_predict_cli(trained, tmp_path, capsys) -> None:
    assert main(["predict-da", str(trained), "where is the blue ball", "yes"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    rows = [line.split("\t") for line in lines]
    assert [(r[0], r[2]) for r in rows] == [("query-w", "where is the blue ball"), ("reply-y", "yes")]
    assert all(0 < float(r[1]) <= 1 for r in rows)     # the calibrated probability of the label
    assert main(["predict-da", str(trained), "--input", str(ASR_CSV), "--out", str(tmp_path / "pred.parquet")]) == 0
    pred = pd.read_parquet(tmp_path / "pred.parquet")
    assert len(pred) == len(pd.read_csv(ASR_CSV)) and set(pred["pred_label"]) <= set(KEYWORDS)
    assert pred["pred_prob"].between(0, 1).all()
    assert main(["predict-da", str(tmp_path), "okay"]) == 2


def test_local_backbone_folder_and_split_column(trained, tmp_path) -> None:
    table = synthetic_table(120, seed=2).assign(label=lambda d: d["label"].str.upper())
    table["split"] = np.resize(["train"] * 8 + ["val", "test"], len(table))
    table.to_parquet(tmp_path / "t.parquet")
    assert main(["train-da", "--data", str(tmp_path / "t.parquet"), "--out", str(tmp_path / "m"),
                 "--backbone", str(trained), "--epochs", "1"]) == 0
    metrics = json.loads((tmp_path / "m" / "metrics.json").read_text())
    assert metrics["backbone"] == str(trained) and metrics["labels"][0].isupper()
    assert (metrics["n_train"], metrics["n_val"], metrics["n_test"]) == (96, 12, 12)


def _bad_tables(tmp: Path) -> dict[str, tuple[Path, str]]:
    good = synthetic_table(60)
    cases: dict[str, tuple[Path, str]] = {}

    def csv(name: str, df: pd.DataFrame, reason: str) -> None:
        df.to_csv(tmp / f"{name}.csv", index=False)
        cases[name] = (tmp / f"{name}.csv", reason)

    csv("missing_column", good.rename(columns={"label": "tag"}), "missing column 'label'")
    csv("one_label", good.assign(label="okay"), "only one label")
    csv("empty", good.iloc[:0], "no rows")
    csv("unknown_split", good.assign(split="dev"), "unknown values ['dev']")
    csv("no_val_rows", good.assign(split=np.resize(["train", "test"], len(good))), "no 'val' rows")
    csv("too_few_rows", good.head(4), "too few rows")
    splits = np.resize(["train"] * 8 + ["val", "test"], len(good))
    csv("augmented_held_out", good.assign(split=splits, augmented=splits == "test"), "augmented rows outside")
    (tmp / "garbage.parquet").write_bytes(b"not parquet at all")
    cases["unreadable"] = (tmp / "garbage.parquet", "unreadable parquet")
    (tmp / "table.txt").write_text("{}")
    cases["not_a_table"] = (tmp / "table.txt", "not a Parquet, CSV or JSON")
    (tmp / "table.json").write_text("{not json")
    cases["unreadable_json"] = (tmp / "table.json", "unreadable json")
    cases["missing_file"] = (tmp / "nope.csv", "table not found")
    return cases


def test_bad_tables_exit_2_and_write_nothing(tmp_path, capsys) -> None:
    for name, (path, reason) in _bad_tables(tmp_path).items():
        out = tmp_path / f"out_{name}"
        assert main(["train-da", "--data", str(path), "--out", str(out)]) == 2, name
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and str(path) in err and reason in err, (name, err)
        assert not out.exists(), name
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_bad_options_exit_2(tmp_path) -> None:
    synthetic_table(60).to_csv(tmp_path / "t.csv", index=False)
    (tmp_path / "cfg.yaml").write_text("train_da:\n  learning_rate: 0.1\n", encoding="utf-8")
    base = ["train-da", "--data", str(tmp_path / "t.csv"), "--out", str(tmp_path / "m")]
    assert main(base + ["--epochs", "0"]) == 2
    assert main(base + ["--max-steps", "0"]) == 2
    assert main(base + ["--config", str(tmp_path / "cfg.yaml")]) == 2
    assert not (tmp_path / "m").exists()


def test_hub_name_fails_fast(tmp_path, capsys) -> None:
    synthetic_table(60).to_csv(tmp_path / "t.csv", index=False)
    start = time.perf_counter()
    code = main(["train-da", "--data", str(tmp_path / "t.csv"), "--out", str(tmp_path / "m"),
                 "--backbone", "albert-base-v2"])
    assert code == 2 and time.perf_counter() - start < 10
    assert "albert-base-v2" in capsys.readouterr().err and not (tmp_path / "m").exists()


# ---------------------------------------------------------------- ASR-like transcripts

@pytest.fixture(scope="module")
def fixture_model(tmp_path_factory) -> TrainResult:
    """The DA classifier trained on the committed fixture corpus (split, augmented, normalised)."""
    examples = parse_corpus(FIXTURE_RAW, CorpusConfig())["da_examples"]
    augmented, _ = augment_examples(split_examples(examples, seed=0), AugmentConfig(), seed=0)
    # the fixture's long-tailed wording needs more epochs than FAST's keyword table
    return train_da(prepare_table(augmented, "fixture"), tmp_path_factory.mktemp("fixture") / "da",
                    dataclasses.replace(FAST, epochs=40), source="fixture")


def test_asr_like_transcripts_beat_the_majority_class(fixture_model) -> None:
    """Hand-written lower-case, unpunctuated, disfluent transcripts: better than any constant label."""
    asr = pd.read_csv(ASR_CSV)
    gold = asr["label"].to_numpy()
    best_constant = asr["label"].value_counts(normalize=True).max()
    albert = float((np.asarray(fixture_model.classifier.predict(asr["text"].tolist())) == gold).mean())
    tfidf = float((fixture_model.baseline.predict([normalise(t) for t in asr["text"]]) == gold).mean())
    print(f"ASR-like accuracy on {len(asr)}: ALBERT {albert:.3f}, TF-IDF {tfidf:.3f}, "
          f"best constant {best_constant:.3f}")
    assert albert >= best_constant + 0.1
    assert tfidf >= best_constant + 0.2
