"""Classify utterances with a DA classifier folder written by `train-da`.

`DAClassifier.load` accepts only a complete, checksummed `train-da` folder (safetensors weights
that fit the configured model, a bijective label map), else one InputError; texts go to the
tokenizer as given (its normaliser is the training one) and, for a context-trained folder, with
their previous turn.
Probabilities are temperature-scaled by the temperature train-da fitted on validation (metrics.json
"calibration"; 1 for a folder without one). `predict-da` prints `label<TAB>probability<TAB>text`
lines (terminal-safe) or writes the --input table with `pred_label` and `pred_prob` to --out. Details: docs/ARCHITECTURE.md, "The DA classifier".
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
import pyarrow as pa  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402
import torch  # noqa: E402
from safetensors import SafetensorError  # noqa: E402
from safetensors.torch import load_file  # noqa: E402
from tokenizers import Tokenizer, normalizers  # noqa: E402
from transformers import (  # noqa: E402
    AutoConfig,
    AutoModelForSequenceClassification,
    AutoTokenizer,
    PretrainedConfig,
    PreTrainedModel,
    PreTrainedTokenizerBase,
    TokenizersBackend,
)

from corpus_tools.core import tables  # noqa: E402
from corpus_tools.core.errors import InputError, terminal_safe  # noqa: E402
from corpus_tools.perception.hf_data import read_text_table  # noqa: E402  (predict-da's reader)
from corpus_tools.perception.textnorm import NORM_FILE, TextNormaliser  # noqa: E402

log = logging.getLogger(__name__)

WEIGHTS_FILE = "model.safetensors"
#: The stage whose folders `DAClassifier.load` accepts, and the files such a folder must hold.
TRAIN_STAGE = "train-da"
MODEL_FILES = (WEIGHTS_FILE, "config.json", "tokenizer.json", "tokenizer_config.json", "metrics.json")
#: The special tokens `hf_tokenizer` carries over from the tokenizer it wraps.
SPECIAL_TOKENS = ("bos_token", "eos_token", "unk_token", "sep_token", "pad_token", "cls_token", "mask_token")


def _check_labels(path: Path, config: PretrainedConfig) -> tuple[str, ...]:
    """id2label must cover 0..n-1 with distinct labels, agree with label2id and num_labels."""
    id2label = {int(k): v for k, v in config.id2label.items()}
    labels = tuple(id2label.get(i) for i in range(len(id2label)))
    if (None in labels or len(set(labels)) != len(labels) or len(labels) != config.num_labels
            or {lab: i for i, lab in enumerate(labels)} != {k: int(v) for k, v in config.label2id.items()}):
        raise InputError(path / "config.json", "inconsistent label maps (id2label, label2id, num_labels)")
    return labels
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


def segment_ids(input_ids: torch.Tensor, sep_id: int) -> torch.Tensor:
    """The token type ids (ALBERT's, BERT's) of a batch of "[CLS] utterance [SEP] context [SEP]" rows: 1 for every
    position after the first [SEP] (the previous turn), 0 before it. The tokenizer returns none."""
    sep = input_ids.eq(sep_id).long()
    return (sep.cumsum(dim=1) - sep).clamp(max=1)


def _steps(normalizer: normalizers.Normalizer | None) -> list[normalizers.Normalizer]:
    """The normalisers a `tokenizers` normaliser applies in turn."""
    if normalizer is None:
        return []
    if isinstance(normalizer, normalizers.Sequence):
        return [step for i in range(len(normalizer)) for step in _steps(normalizer[i])]
    return [normalizer]


def hf_tokenizer(base: PreTrainedTokenizerBase, normaliser: TextNormaliser | None, max_length: int,
                 segments: bool = False) -> TokenizersBackend:
    """`base` as a generic `tokenizers`-backed tokenizer that normalises raw text itself.

    `normaliser` runs before `base`'s own normalisation, inside the backend (tokenizer.json), so
    `AutoTokenizer` and `transformers.pipeline` on a saved folder tokenise raw text exactly as
    `DAClassifier` and training do. The generic class matters: `AlbertTokenizer.from_pretrained`
    rebuilds its normaliser from its own settings and would drop this one. With `segments` the
    tokenizer also returns token type ids (1 from the second segment on, as `segment_ids`).
    """
    backend = Tokenizer.from_str(base.backend_tokenizer.to_str())
    backend.no_truncation()
    backend.no_padding()
    if normaliser is not None:   # one flat sequence: loaders look for a SentencePiece charsmap at its top level
        backend.normalizer = normalizers.Sequence(_steps(normaliser.normalizer) + _steps(backend.normalizer))
    names = ["input_ids", "token_type_ids", "attention_mask"] if segments else ["input_ids", "attention_mask"]
    special = {name: str(getattr(base, name)) for name in SPECIAL_TOKENS if getattr(base, name, None) is not None}
    return TokenizersBackend(tokenizer_object=backend, model_input_names=names, model_max_length=max_length, **special)


def is_prediction_table(path: Path) -> bool:
    """Whether `path` is a table `predict-da --out` wrote (it has the pred_label and pred_prob columns)."""
    try:
        if path.suffix.lower() == ".parquet":
            names = pq.read_schema(path).names
        elif path.suffix.lower() == ".csv":
            with open(path, encoding="utf-8") as fh:
                names = fh.readline().strip().split(",")
        else:
            return False
    except (OSError, UnicodeDecodeError, pa.ArrowException):
        return False
    return {"pred_label", "pred_prob"} <= set(names)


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

    Texts go to the tokenizer as given: a model trained on normalised text has the normaliser in
    its tokenizer (`hf_tokenizer`). Probabilities are softmax(logits / temperature): the calibrated
    ones of a folder whose metrics.json holds a fitted temperature.
    """

    def __init__(self, model: PreTrainedModel, tokenizer: PreTrainedTokenizerBase,
                 max_length: int = 64, batch_size: int = 64, cache_size: int = 4096,
                 context: dict[str, str | None] | None = None, temperature: float = 1.0) -> None:
        self.model = model.eval()
        #: divides the logits before the softmax (temperature scaling; the predicted label is unchanged)
        self.temperature = temperature
        #: the `context_strings` columns the model was trained with; None for an utterance-only model
        self.context = context
        self.tokenizer = tokenizer
        self.max_length = max_length
        self.batch_size = batch_size
        self.cache_size = cache_size
        self._cache: OrderedDict[str | tuple[str, str], np.ndarray] = OrderedDict()
        id2label = model.config.id2label
        self.labels: tuple[str, ...] = tuple(id2label[i] for i in range(len(id2label)))

    @classmethod
    def load(cls, path: str | Path, batch_size: int = 64, cache_size: int = 4096,
             threads: int | None = 1) -> DAClassifier:
        """Load a `train-da` folder; `threads` sets torch's thread count (None leaves it alone).

        A folder written before the normaliser moved into the tokenizer (with `textnorm.json`, whose
        tokenizer is an `AlbertTokenizer`) still loads: its stored normaliser is put into the tokenizer.
        """
        path = Path(path)
        if not (path / WEIGHTS_FILE).is_file():
            raise InputError(path, f"no {WEIGHTS_FILE}: not a DA classifier folder written by train-da")
        tables.verify_dir(path, TRAIN_STAGE, MODEL_FILES)
        if threads is not None:
            torch.set_num_threads(threads)
        try:
            config = AutoConfig.from_pretrained(path, local_files_only=True)
            _check_labels(path, config)
            state = load_file(str(path / WEIGHTS_FILE))
            with torch.device("meta"):  # shapes only: a config.json that asks for huge layers allocates nothing
                shapes = AutoModelForSequenceClassification.from_config(config).state_dict()
            tables.check_state_dict(path / WEIGHTS_FILE, state, shapes)
            model = AutoModelForSequenceClassification.from_config(config)  # as large as the weights on disk
            model.load_state_dict(state, strict=True)
            tokenizer = AutoTokenizer.from_pretrained(path, local_files_only=True)
            metrics = json.loads((path / "metrics.json").read_text(encoding="utf-8"))
            trained_normalised = metrics.get("normalised")
            temperature = float((metrics.get("calibration") or {}).get("temperature", 1.0))
        except (OSError, ValueError, TypeError, KeyError, RuntimeError, SafetensorError) as exc:
            raise InputError(path, f"cannot load the classifier ({exc.__class__.__name__}: {exc})") from None
        if not (np.isfinite(temperature) and temperature > 0):
            raise InputError(path / "metrics.json", f"calibration temperature {temperature} is not a positive number")
        if len(tokenizer) > config.vocab_size:
            raise InputError(path, f"tokenizer of {len(tokenizer)} entries exceeds the model's vocabulary "
                                   f"({config.vocab_size}): tokenizer and weights do not belong together")
        legacy = TextNormaliser.load(path)
        # train-da keeps the normaliser in tokenizer.json (a generic tokenizer); earlier versions kept
        # it in NORM_FILE beside an AlbertTokenizer
        expect_legacy = bool(trained_normalised) and type(tokenizer) is not TokenizersBackend
        if (legacy is not None) != expect_legacy:
            raise InputError(path, "metrics.json says the model was trained on "
                                   f"{'normalised' if trained_normalised else 'raw'} text but the folder "
                                   f"{'lacks' if expect_legacy else 'has'} {NORM_FILE} for its tokenizer")
        max_length = min(tokenizer.model_max_length, model.config.max_position_embeddings)
        if legacy is not None:
            tokenizer = hf_tokenizer(tokenizer, legacy, max_length)
        context_file = path / CONTEXT_FILE
        context = json.loads(context_file.read_text(encoding="utf-8")) if context_file.is_file() else None
        return cls(model.eval(), tokenizer, max_length=max_length, batch_size=batch_size, cache_size=cache_size,
                   context=context, temperature=temperature)

    @torch.inference_mode()
    def logits(self, texts: Sequence[str], contexts: Sequence[str] | None = None) -> np.ndarray:
        """Raw (unscaled) logits, batched over texts sorted by length (less padding); contexts as segment 2."""
        texts = list(texts)
        pairs = None if contexts is None else list(contexts)
        order = np.argsort([len(t) for t in texts], kind="stable")
        out = np.empty((len(texts), len(self.labels)), dtype=np.float32)
        for start in range(0, len(texts), self.batch_size):
            idx = order[start:start + self.batch_size]
            second = None if pairs is None else [pairs[i] for i in idx]
            enc = self.tokenizer([texts[i] for i in idx], second, padding=True, truncation=True,
                                 max_length=self.max_length, return_tensors="pt")
            if self.context is not None and self.context.get("segment_ids"):
                enc["token_type_ids"] = segment_ids(enc["input_ids"], self.tokenizer.sep_token_id)
            else:   # context.json decides: a model trained without segment ids gets none
                enc.pop("token_type_ids", None)
            out[idx] = self.model(**enc).logits.float().numpy()
        return out

    def _compute(self, texts: Sequence[str], contexts: Sequence[str] | None = None) -> np.ndarray:
        """Calibrated class probabilities: softmax(logits / temperature)."""
        return torch.softmax(torch.from_numpy(self.logits(texts, contexts)) / self.temperature, dim=-1).numpy()

    def predict_proba(self, texts: Sequence[str], contexts: Sequence[str] | None = None) -> np.ndarray:
        """(n_texts, n_labels) calibrated probabilities, columns in `self.labels` order.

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
        return self.predict_with_confidence(texts, contexts)[0]

    def predict_with_confidence(self, texts: Sequence[str], contexts: Sequence[str] | None = None
                                ) -> tuple[list[str], np.ndarray]:
        """The most probable label per text and its calibrated probability [n]."""
        proba = self.predict_proba(texts, contexts)
        return [self.labels[i] for i in proba.argmax(axis=1)], proba.max(axis=1)


def run(args: argparse.Namespace) -> int:
    if args.batch_size < 1:
        raise InputError("--batch-size", f"must be a positive integer, got {args.batch_size}")
    blank = [i for i, t in enumerate(args.texts) if not t.strip()]
    if blank:
        raise InputError("command line", f"text {blank[0] + 1} is empty: nothing to classify")
    df = None
    if args.input is not None:
        df = read_text_table(args.input)
        if args.text_col not in df.columns:
            raise InputError(args.input, f"missing column {args.text_col!r} (columns: {list(df.columns)})")
    elif args.out is not None:
        raise InputError(args.out, "--out needs --input")
    if args.out is not None:  # never an input, a raw file or another stage's output
        tables.check_output_file(args.out, "predict-da", inputs=[args.input, args.model_dir], mine=is_prediction_table)
    clf = DAClassifier.load(args.model_dir, batch_size=args.batch_size)
    proba = clf.predict_proba(args.texts)
    for row, text in zip(proba, args.texts):
        print(f"{clf.labels[int(row.argmax())]}\t{row.max():.3f}\t{terminal_safe(text)}")
    if df is not None:
        column = df[args.text_col]
        usable = column.map(lambda t: isinstance(t, str) and bool(t.strip())).to_numpy(bool)
        if not usable.all():
            log.warning("%s: %d rows without a text (empty, missing or not text) get no label",
                        args.input, int((~usable).sum()))
        texts = column.where(usable, "").astype(str).tolist()
        contexts = None
        if clf.context is not None:   # the previous turns, from the columns the model was trained with
            ctx = clf.context
            contexts = context_strings(df.assign(**{args.text_col: column.where(usable, None)}),
                                       ctx["dialogue_col"], ctx["order_col"], args.text_col, ctx.get("speaker_col"),
                                       args.input, ctx.get("label_col")).tolist()
        keep = [i for i, ok in enumerate(usable) if ok]
        proba = clf.predict_proba([texts[i] for i in keep], None if contexts is None else [contexts[i] for i in keep])
        labels = np.full(len(texts), None, dtype=object)
        probs = np.full(len(texts), np.nan)
        labels[usable] = [clf.labels[i] for i in proba.argmax(axis=1)]
        probs[usable] = proba.max(axis=1) if len(proba) else []
        if args.out is not None:
            write_text_table(df.assign(pred_label=labels, pred_prob=probs), args.out)
        else:
            for label, prob, text in zip(labels, probs, texts):
                print(f"{label or '-'}\t{'-' if np.isnan(prob) else f'{prob:.3f}'}\t{terminal_safe(text)}")
    n = len(args.texts) + (0 if df is None else len(df))
    log.info("classified %d utterances%s", n, f" -> {args.out}" if args.out else "")
    return 0
