"""Classify utterances with a DA classifier folder written by `train-da`.

`DAClassifier.load(folder)` reads the model and tokenizer with
`from_pretrained` (safetensors only, no pickle, never the network) and
classifies texts in batches. A folder trained on normalised text holds the
normaliser's settings (`textnorm.json`, see `corpus_tools.perception.textnorm`): every text
is normalised the same way before it is classified, so raw transcripts can be
passed as they come. Results are cached per distinct string (LRU), since
callers such as the user simulator classify a finite pool of utterances many
times.

A folder trained with context (`train-da --dialogue-col --order-col`, see
`context_strings`) holds `context.json` and classifies an utterance together
with its previous turn, passed as a second input segment: `predict(texts,
contexts)`, and `predict-da --input` derives the contexts from the same
columns of the input table.

CLI: `corpus-tools predict-da MODEL_DIR [TEXT ...] [--input FILE --text-col text --out FILE]`
prints `label<TAB>text` lines, or writes the input table with `pred_label` and
`pred_prob` columns to `--out` (Parquet or CSV by suffix).
"""

from __future__ import annotations

import argparse
import io
import json
import logging
import os
import re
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
CONTEXT_FILE = "context.json"
#: The context of a dialogue's first turn, and the markers of who spoke the previous turn.
NO_CONTEXT, SAME_SPEAKER, OTHER_SPEAKER = "start", "same", "other"


def act_token(label: str) -> str:
    """A dialogue act as one word the normaliser keeps ("query-yn" -> "queryyn")."""
    return re.sub(r"[^a-z0-9]", "", label.lower())


def context_strings(df: pd.DataFrame, dialogue_col: str, order_col: str, text_col: str = "text",
                    speaker_col: str | None = None, source: object = "<table>",
                    label_col: str | None = None) -> pd.Series:
    """The previous turn of each row, as the classifier's second segment: "[same|other] [act] <previous text>".

    Turns are ordered by `order_col` within each `dialogue_col` group (rows
    without text are skipped); the first turn of a dialogue gets "start". With
    `speaker_col`, the previous turn is marked as the same or the other speaker's;
    with `label_col`, its act (`act_token`) precedes its text: the annotated act
    in training, a known or predicted one in use.
    """
    missing = [c for c in (dialogue_col, order_col, text_col, speaker_col, label_col)
               if c is not None and c not in df.columns]
    if missing:
        raise InputError(source, f"missing context column(s) {missing} (columns: {list(df.columns)})")
    if df[order_col].isna().any():
        raise InputError(source, f"order column {order_col!r} has empty values")
    said = df[df[text_col].notna()]
    ordered = said.sort_values([dialogue_col, order_col], kind="stable")
    group = ordered.groupby(dialogue_col, sort=False)
    prev_text = group[text_col].shift(1)
    if label_col is not None:
        prev_act = group[label_col].shift(1)
        prev_text = pd.Series([None if t is None or pd.isna(t) else f"{act_token(str(a))} {t}"
                               for a, t in zip(prev_act, prev_text)], index=ordered.index)
    context = prev_text.astype(object).where(prev_text.notna(), None)
    if speaker_col is not None:
        same = ordered[speaker_col].eq(group[speaker_col].shift(1))
        marker = np.where(same, SAME_SPEAKER, OTHER_SPEAKER)
        context = pd.Series([None if c is None else f"{m} {c}" for m, c in zip(marker, context)], index=ordered.index)
    return context.fillna(NO_CONTEXT).reindex(df.index).fillna(NO_CONTEXT).astype(str)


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
                 normaliser: TextNormaliser | None = None, context: dict[str, str | None] | None = None) -> None:
        self.model = model.eval()
        #: the `context_strings` columns the model was trained with; None for an utterance-only model
        self.context = context
        self.tokenizer = tokenizer
        self.normaliser = normaliser
        self.max_length = max_length
        self.batch_size = batch_size
        self.cache_size = cache_size
        self._cache: OrderedDict[str | tuple[str, str], np.ndarray] = OrderedDict()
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
        context_file = path / CONTEXT_FILE
        context = json.loads(context_file.read_text(encoding="utf-8")) if context_file.is_file() else None
        return cls(model, tokenizer, max_length=max_length, batch_size=batch_size, cache_size=cache_size,
                   normaliser=TextNormaliser.load(path), context=context)

    def _norm(self, text: str) -> str:
        return self.normaliser(text) if self.normaliser is not None else text

    @torch.inference_mode()
    def _compute(self, texts: Sequence[str], contexts: Sequence[str] | None = None) -> np.ndarray:
        """Class probabilities, batched over texts sorted by length (less padding); contexts as segment 2."""
        texts = [self._norm(t) for t in texts]
        pairs = None if contexts is None else [self._norm(c) for c in contexts]
        order = np.argsort([len(t) for t in texts], kind="stable")
        out = np.empty((len(texts), len(self.labels)), dtype=np.float32)
        for start in range(0, len(texts), self.batch_size):
            idx = order[start:start + self.batch_size]
            second = None if pairs is None else [pairs[i] for i in idx]
            enc = self.tokenizer([texts[i] for i in idx], second, padding=True, truncation=True,
                                 max_length=self.max_length, return_tensors="pt")
            logits = self.model(**enc).logits
            out[idx] = torch.softmax(logits, dim=-1).numpy()
        return out

    def predict_proba(self, texts: Sequence[str], contexts: Sequence[str] | None = None) -> np.ndarray:
        """(n_texts, n_labels) probabilities, columns in `self.labels` order.

        A context-aware model takes one context per text (`context_strings`; "start" when none is
        known); an utterance-only model refuses contexts.
        """
        texts = list(texts)
        if contexts is not None:
            contexts = list(contexts)
            if self.context is None or len(contexts) != len(texts):
                raise ValueError("contexts need a context-aware model and one context per text")
        elif self.context is not None:
            contexts = [NO_CONTEXT] * len(texts)
        keys = list(zip(texts, contexts)) if contexts is not None else texts
        if self.cache_size <= 0 or not texts:
            return self._compute(texts, contexts) if texts else np.empty((0, len(self.labels)), np.float32)
        missing = list(dict.fromkeys(k for k in keys if k not in self._cache))
        if missing:
            new_texts = [k[0] for k in missing] if contexts is not None else missing
            new_contexts = [k[1] for k in missing] if contexts is not None else None
            for key, row in zip(missing, self._compute(new_texts, new_contexts)):
                self._cache[key] = row
        rows = []
        for key in keys:
            self._cache.move_to_end(key)
            rows.append(self._cache[key])
        while len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)
        return np.stack(rows)

    def predict(self, texts: Sequence[str], contexts: Sequence[str] | None = None) -> list[str]:
        """The most probable label per text (with its previous turn for a context-aware model)."""
        proba = self.predict_proba(texts, contexts)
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
        contexts = None
        if clf.context is not None:   # the previous turns, from the columns the model was trained with
            ctx = clf.context
            contexts = context_strings(df.assign(**{args.text_col: df[args.text_col].fillna("")}),
                                       ctx["dialogue_col"], ctx["order_col"], args.text_col, ctx.get("speaker_col"),
                                       args.input, ctx.get("label_col")).tolist()
        texts = df[args.text_col].fillna("").astype(str).tolist()
        proba = clf.predict_proba(texts, contexts)
        labels = [clf.labels[i] for i in proba.argmax(axis=1)]
        if args.out is not None:
            write_text_table(df.assign(pred_label=labels, pred_prob=proba.max(axis=1)), args.out)
        else:
            for label, text in zip(labels, texts):
                print(f"{label}\t{text}")
    n = len(args.texts) + (0 if df is None else len(df))
    log.info("classified %d utterances%s", n, f" -> {args.out}" if args.out else "")
    return 0
