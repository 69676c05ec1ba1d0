"""Classify utterances with a DA classifier folder written by `train-da`.

`DAClassifier.load(folder)` reads the model and tokenizer with
`from_pretrained` (safetensors only, no pickle, never the network) and
classifies texts in batches. A folder trained on normalised text holds the
normaliser's settings (`textnorm.json`, see `corpus_tools.perception.textnorm`): every text
is normalised the same way before it is classified, so raw transcripts can be
passed as they come. Results are cached per distinct string (LRU), since
callers such as the user simulator classify a finite pool of utterances many
times.

CLI: `corpus-tools predict-da MODEL_DIR [TEXT ...] [--input FILE --text-col text --out FILE]`
prints `label<TAB>text` lines, or writes the input table with `pred_label` and
`pred_prob` columns to `--out` (Parquet or CSV by suffix).
"""

from __future__ import annotations

import argparse
import io
import logging
import os
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import torch  # noqa: E402
from safetensors import SafetensorError  # noqa: E402
from transformers import (  # noqa: E402
    AlbertForSequenceClassification,
    AlbertTokenizer,
    PreTrainedTokenizerBase,
)

from corpus_tools.core import tables  # noqa: E402
from corpus_tools.core.errors import InputError  # noqa: E402
from corpus_tools.perception.textnorm import TextNormaliser  # noqa: E402

log = logging.getLogger(__name__)

WEIGHTS_FILE = "model.safetensors"


def read_text_table(path: str | Path) -> pd.DataFrame:
    """A Parquet (.parquet/.pq) or CSV (.csv) table; InputError naming the file otherwise."""
    path = Path(path)
    suffix = path.suffix.lower()
    if not path.is_file():
        raise InputError(path, "table not found")
    try:
        if suffix in (".parquet", ".pq"):
            return pd.read_parquet(path)
        if suffix == ".csv":
            return pd.read_csv(path, dtype=str, keep_default_na=False, na_values=[""])
    except Exception as exc:  # pandas/pyarrow raise many types for a corrupt file
        raise InputError(path, f"unreadable {suffix[1:]} table ({exc.__class__.__name__})") from None
    raise InputError(path, f"not a Parquet or CSV table (suffix {suffix or 'missing'})")


def write_text_table(df: pd.DataFrame, path: str | Path) -> None:
    """Write Parquet or CSV (by suffix) atomically."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        tables.atomic_write_text(df.to_csv(index=False), path)
    else:
        buf = io.BytesIO()
        df.to_parquet(buf, index=False)
        tables.atomic_write_bytes(buf.getvalue(), path)


class DAClassifier:
    """A sequence-classification model and its tokenizer, with batching and a per-string LRU cache.

    `normaliser` (None: texts as given) is applied to every text before tokenisation; it must be
    the one the model was trained with.
    """

    def __init__(self, model: AlbertForSequenceClassification, tokenizer: PreTrainedTokenizerBase,
                 max_length: int = 64, batch_size: int = 64, cache_size: int = 4096,
                 normaliser: TextNormaliser | None = None) -> None:
        self.model = model.eval()
        self.tokenizer = tokenizer
        self.normaliser = normaliser
        self.max_length = max_length
        self.batch_size = batch_size
        self.cache_size = cache_size
        self._cache: OrderedDict[str, np.ndarray] = OrderedDict()
        id2label = model.config.id2label
        self.labels: tuple[str, ...] = tuple(id2label[i] for i in range(len(id2label)))

    @classmethod
    def load(cls, path: str | Path, batch_size: int = 64, cache_size: int = 4096,
             threads: int | None = 1) -> DAClassifier:
        """Load a `train-da` folder; `threads` sets torch's thread count (None leaves it alone)."""
        path = Path(path)
        if not (path / WEIGHTS_FILE).is_file():
            raise InputError(path, f"no {WEIGHTS_FILE}: not a DA classifier folder written by train-da")
        if threads is not None:
            torch.set_num_threads(threads)
        try:
            tokenizer = AlbertTokenizer.from_pretrained(path, local_files_only=True)
            model = AlbertForSequenceClassification.from_pretrained(path, use_safetensors=True, local_files_only=True)
        except (OSError, ValueError, SafetensorError) as exc:
            raise InputError(path, f"cannot load the classifier ({exc.__class__.__name__}: {exc})") from None
        max_length = min(tokenizer.model_max_length, model.config.max_position_embeddings)
        return cls(model, tokenizer, max_length=max_length, batch_size=batch_size, cache_size=cache_size,
                   normaliser=TextNormaliser.load(path))

    @torch.inference_mode()
    def _compute(self, texts: Sequence[str]) -> np.ndarray:
        """Class probabilities, batched over texts sorted by length (less padding)."""
        if self.normaliser is not None:
            texts = [self.normaliser(t) for t in texts]
        order = np.argsort([len(t) for t in texts], kind="stable")
        out = np.empty((len(texts), len(self.labels)), dtype=np.float32)
        for start in range(0, len(texts), self.batch_size):
            idx = order[start:start + self.batch_size]
            enc = self.tokenizer([texts[i] for i in idx], padding=True, truncation=True,
                                 max_length=self.max_length, return_tensors="pt")
            logits = self.model(**enc).logits
            out[idx] = torch.softmax(logits, dim=-1).numpy()
        return out

    def predict_proba(self, texts: Sequence[str]) -> np.ndarray:
        """(n_texts, n_labels) probabilities, columns in `self.labels` order."""
        texts = list(texts)
        if self.cache_size <= 0:
            return self._compute(texts) if texts else np.empty((0, len(self.labels)), np.float32)
        missing = list(dict.fromkeys(t for t in texts if t not in self._cache))
        if missing:
            for text, row in zip(missing, self._compute(missing)):
                self._cache[text] = row
        rows = []
        for text in texts:
            self._cache.move_to_end(text)
            rows.append(self._cache[text])
        while len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)
        return np.stack(rows) if rows else np.empty((0, len(self.labels)), np.float32)

    def predict(self, texts: Sequence[str]) -> list[str]:
        """The most probable label per text."""
        proba = self.predict_proba(texts)
        return [self.labels[i] for i in proba.argmax(axis=1)]


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model_dir", type=Path, help="folder written by train-da")
    parser.add_argument("texts", nargs="*", help="utterances to classify")
    parser.add_argument("--input", type=Path, help="Parquet or CSV table of utterances")
    parser.add_argument("--text-col", default="text", help="text column of --input (default text)")
    parser.add_argument("--out", type=Path, help="write the --input table with pred_label/pred_prob here")
    parser.add_argument("--batch-size", type=int, default=64)


def run(args: argparse.Namespace) -> int:
    df = None
    if args.input is not None:
        df = read_text_table(args.input)
        if args.text_col not in df.columns:
            raise InputError(args.input, f"missing column {args.text_col!r} (columns: {list(df.columns)})")
    elif args.out is not None:
        raise InputError(args.out, "--out needs --input")
    clf = DAClassifier.load(args.model_dir, batch_size=args.batch_size)
    for label, text in zip(clf.predict(args.texts), args.texts):
        print(f"{label}\t{text}")
    if df is not None:
        texts = df[args.text_col].fillna("").astype(str).tolist()
        proba = clf.predict_proba(texts)
        labels = [clf.labels[i] for i in proba.argmax(axis=1)]
        if args.out is not None:
            write_text_table(df.assign(pred_label=labels, pred_prob=proba.max(axis=1)), args.out)
        else:
            for label, text in zip(labels, texts):
                print(f"{label}\t{text}")
    n = len(args.texts) + (0 if df is None else len(df))
    log.info("classified %d utterances%s", n, f" -> {args.out}" if args.out else "")
    return 0
