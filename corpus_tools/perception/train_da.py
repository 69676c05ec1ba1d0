"""Train the ALBERT dialogue-act classifier on any (text, label) table.

Input: a Parquet, CSV or JSON table (read through `datasets`) with a text and a label column and
optionally a split column (without one, an 80/10/10 split stratified by label); --dialogue-col and
--order-col make the classifier read each utterance with its previous turn. Texts are normalised to
an ASR-like form by the tokenizer's own normaliser; the folder gets a model card (README.md).
The default `tiny` backbone is trained from scratch for a CPU; `minilm` (the hash-checked
all-MiniLM-L6-v2 snapshot, `pretrained.py`) or any local Hugging Face encoder folder is fine-tuned
with a new head instead, and the model hub is never contacted. The probabilities are calibrated by
a temperature fitted on the validation split (`calibration.py`). Same table, config and seed: byte-identical
folder. Refusals, training and outputs: docs/ARCHITECTURE.md, "The DA classifier".
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import io
import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import sentencepiece as spm  # noqa: E402
import torch  # noqa: E402
from sklearn.feature_extraction.text import TfidfVectorizer  # noqa: E402
from sklearn.linear_model import LogisticRegression  # noqa: E402
from sklearn.metrics import (  # noqa: E402
    accuracy_score,
    confusion_matrix,
    f1_score,
    precision_recall_fscore_support,
)
from sklearn.pipeline import FeatureUnion, Pipeline, make_pipeline  # noqa: E402
from transformers import (  # noqa: E402
    AlbertConfig,
    AlbertForSequenceClassification,
    AlbertTokenizer,
    AutoModelForSequenceClassification,
    AutoTokenizer,
    PreTrainedModel,
    PreTrainedTokenizerBase,
    get_linear_schedule_with_warmup,
    set_seed,
)
from transformers.utils import logging as hf_logging  # noqa: E402

from corpus_tools.core.config import load_settings  # noqa: E402
from corpus_tools.core.errors import InputError  # noqa: E402
from corpus_tools.core.plotting import new_figure, save_png  # noqa: E402
from corpus_tools.core.progress import progress_bar  # noqa: E402
from corpus_tools.core.tables import check_output_dir, read_provenance, staged_dir  # noqa: E402
from corpus_tools.corpus.split import SPLITS, session_splits, stratified_split  # noqa: E402
from corpus_tools.perception.classifier import (  # noqa: E402
    CONTEXT_FILE,
    NO_CONTEXT,
    DAClassifier,
    context_strings,
    hf_tokenizer,
    read_text_table,
    segment_ids,
)
from corpus_tools.perception.calibration import calibration_report, plot_reliability  # noqa: E402
from corpus_tools.perception.hf_data import tokenise  # noqa: E402
from corpus_tools.perception.model_card import CARD_FILE, model_card  # noqa: E402
from corpus_tools.perception.pretrained import MINILM, minilm_folder  # noqa: E402
from corpus_tools.perception.settings import TINY, DATrainConfig  # noqa: E402
from corpus_tools.perception.textnorm import TextNormaliser  # noqa: E402

log = logging.getLogger(__name__)

STAGE = "train-da"
#: Share of rows without a text or label above which the table is refused (below: dropped, warned).
MAX_MISSING_SHARE = 0.05
#: Most distinct labels accepted (the TF-IDF baseline's memory grows with labels x features).
MAX_LABELS = 500
#: Labels with fewer training rows than this are named in a warning (their scores are noise).
FEW_TRAIN_ROWS = 5
SPIECE = "spiece.model"
#: Key of `prepare_table`'s table attrs saying how the split was made.
SPLIT_PROTOCOL = "split_protocol"


# ---------------------------------------------------------------- input table

def prepare_table(df: pd.DataFrame, source: object, text_col: str = "text", label_col: str = "label",
                  split_col: str = "split", val: float = 0.1, test: float = 0.1,
                  seed: int = 0, context: dict[str, str | None] | None = None) -> pd.DataFrame:
    """Columns text/label/split/augmented, the split taken from the table or made here; InputError if unusable.

    `attrs[SPLIT_PROTOCOL]` says which (metrics.json and the model card report it).

    `context` ({"dialogue_col", "order_col", "speaker_col"}) adds a `context` column, the previous
    turn (`classifier.context_strings`); a split made here then keeps each dialogue on one side.
    """
    if text_col == label_col:
        raise InputError(source, f"the text and the label column are the same column {text_col!r}")
    for col in (text_col, label_col):
        if col not in df.columns:
            raise InputError(source, f"missing column {col!r} (columns: {list(df.columns)})")
    out = pd.DataFrame({"text": df[text_col], "label": df[label_col]})
    if context is not None:   # augmented copies take the previous turn of the row they copy
        dialogue, order = context["dialogue_col"], context["order_col"]
        original = df[~_as_bool(df["augmented"])] if "augmented" in df.columns else df
        previous = context_strings(original, dialogue, order, text_col, context.get("speaker_col"), source,
                                   context.get("label_col"))
        lookup = dict(zip(zip(original[dialogue], original[order]), previous))
        out["context"] = [lookup.get(key, NO_CONTEXT) for key in zip(df[dialogue], df[order])]
        out["dialogue"] = df[dialogue].astype(str)
    out["split"] = df[split_col] if split_col in df.columns else None
    out["augmented"] = _as_bool(df["augmented"]) if "augmented" in df.columns else False
    for col in ("text", "label"):
        odd = out[col].map(lambda v: not (isinstance(v, (str, bytes)) or pd.api.types.is_scalar(v) and pd.isna(v)))
        if odd.any():
            value = out[col][odd].iloc[0]
            raise InputError(source, f"{col} column holds non-text values (e.g. {type(value).__name__} "
                                     f"{str(value)[:40]!r} in row {int(odd.to_numpy().argmax())}); cast it to text")
    blank = out["text"].isna() | out["label"].isna()
    if blank.any():
        share = float(blank.mean())
        if share > MAX_MISSING_SHARE:
            raise InputError(source, f"{int(blank.sum())} of {len(out)} rows ({share:.0%}) lack a text or label "
                                     f"(more than {MAX_MISSING_SHARE:.0%}): fix the table")
        log.warning("%s: %d rows without a text or label ignored", source, int(blank.sum()))
    try:
        out = out.loc[~blank].astype({"text": str, "label": str}).reset_index(drop=True)
    except UnicodeDecodeError as exc:
        raise InputError(source, f"text or label column holds bytes that are not UTF-8 ({exc.reason})") from None
    blank = out["text"].str.strip().eq("") | out["label"].str.strip().eq("")
    if blank.any():
        log.warning("%s: %d rows without text or label ignored", source, int(blank.sum()))
        out = out.loc[~blank].reset_index(drop=True)
    if out.empty:
        raise InputError(source, "no rows with a text and a label")
    if out["label"].nunique() < 2:
        raise InputError(source, f"only one label ({out['label'].iloc[0]!r}); a classifier needs at least two")
    if out["split"].isna().all():
        if out["augmented"].any():
            raise InputError(source, "augmented rows but no split column: split before augmenting")
        if context is not None:  # every dialogue on one side: the corpus's session split, by dialogue
            dialogues = out["dialogue"].astype(str)
            by = session_splits(dialogues.unique().tolist(), val, test, seed, source)
            out["split"] = dialogues.map(dict(zip(by["session_id"], by["split"], strict=True))).to_numpy()
            protocol = "whole dialogues"
        else:
            out["split"] = stratified_split(out["label"], val, test, seed, source)
            protocol = "stratified by label"
        protocol = f"made by train-da, {protocol} (val {val:g}, test {test:g}, seed {seed})"
    else:
        _check_split(out, source, split_col)
        protocol = f"the table's {split_col!r} column"
    if out.loc[out["split"] == "train", "label"].nunique() < 2:
        raise InputError(source, "the training split holds fewer than two labels")
    _check_label_names(out, source)
    out.attrs[SPLIT_PROTOCOL] = protocol
    return out


def _check_label_names(df: pd.DataFrame, source: object) -> None:
    """Labels must be distinct names (no case or space variants), all seen in training, not too
    many, and at least two of them with two training rows; classes with few rows are warned."""
    labels = sorted(df["label"].unique())
    spaced = [lab for lab in labels if lab != lab.strip()]
    if spaced:
        raise InputError(source, f"labels with leading or trailing spaces {spaced[:3]}: strip them")
    folded: dict[str, str] = {}
    for lab in labels:
        if lab.casefold() in folded:
            raise InputError(source, f"labels {folded[lab.casefold()]!r} and {lab!r} differ only in case")
        folded[lab.casefold()] = lab
    if len(labels) > MAX_LABELS:
        raise InputError(source, f"{len(labels)} distinct labels (at most {MAX_LABELS}): is the label column right?")
    train = df.loc[df["split"] == "train", "label"].value_counts()
    unseen = [lab for lab in labels if lab not in train.index]
    if unseen:
        raise InputError(source, f"labels {unseen[:5]} occur only outside the training split: "
                                 "the classifier cannot learn them")
    if (train >= 2).sum() < 2:
        raise InputError(source, "fewer than two labels have two training rows: nothing to learn from")
    few = sorted(train[train < FEW_TRAIN_ROWS].index)
    if few:
        log.warning("%s: labels with fewer than %d training rows (their scores are noise): %s",
                    source, FEW_TRAIN_ROWS, few[:10])


def _as_bool(values: pd.Series) -> pd.Series:
    """A boolean column from Parquet (bool) or CSV (text such as "True"/"false"/"1")."""
    if pd.api.types.is_bool_dtype(values):
        return values.fillna(False).astype(bool)
    return values.astype(str).str.strip().str.lower().isin({"true", "1", "yes"})


def _check_split(df: pd.DataFrame, source: object, split_col: str) -> None:
    values = df["split"]
    if values.isna().any():
        raise InputError(source, f"split column {split_col!r} has {int(values.isna().sum())} empty values")
    unknown = sorted(set(values) - set(SPLITS))
    if unknown:
        raise InputError(source, f"split column {split_col!r} has unknown values {unknown} (allowed: {list(SPLITS)})")
    for name in SPLITS:
        if not (values == name).any():
            raise InputError(source, f"split column {split_col!r} has no {name!r} rows (too few rows for a split)")
    if (df["augmented"] & (values != "train")).any():
        raise InputError(source, "augmented rows outside the training split")


# ---------------------------------------------------------------- backbone

def check_backbone(backbone: str) -> Path | None:
    """None for `tiny`, the checked snapshot folder for `minilm`, else the local folder (or cached
    model folder) of a pretrained encoder."""
    if backbone == TINY:
        return None
    if backbone == MINILM:
        return minilm_folder()
    path = Path(backbone)
    if path.is_dir():
        return path
    try:
        from huggingface_hub import snapshot_download
        return Path(snapshot_download(backbone, local_files_only=True))
    except Exception:  # not cached / not a valid repo name: either way unusable offline
        raise InputError(backbone, "not a local folder and not in the local model cache; the model hub is "
                                   "not used (offline): download the model and pass its folder") from None


def train_sentencepiece(texts: list[str], folder: Path, vocab_size: int) -> AlbertTokenizer:
    """A unigram SentencePiece model on `texts`, wrapped as an ALBERT tokenizer (ids match the pieces)."""
    lowered = [t.lower() for t in texts]  # the ALBERT tokenizer lower-cases before SentencePiece
    n_chars = len(set("".join(lowered)))
    model = io.BytesIO()  # not model_prefix: the model would record that (temporary) path
    spm.SentencePieceTrainer.train(
        sentence_iterator=iter(lowered), model_writer=model,
        vocab_size=max(vocab_size, n_chars + 8), model_type="unigram", hard_vocab_limit=False,
        character_coverage=1.0, pad_id=0, unk_id=1, bos_id=-1, eos_id=-1,
        control_symbols=["[CLS]", "[SEP]", "[MASK]"], num_threads=1, minloglevel=2)
    (folder / SPIECE).write_bytes(model.getvalue())
    tokenizer = AlbertTokenizer.from_pretrained(folder, local_files_only=True)
    n_pieces = spm.SentencePieceProcessor(model_file=str(folder / SPIECE)).get_piece_size()
    if len(tokenizer) != n_pieces:
        raise RuntimeError(f"tokenizer has {len(tokenizer)} entries but SentencePiece {n_pieces} pieces")
    return tokenizer


def build_model(cfg: DATrainConfig, backbone: Path | None, tokenizer_dir: Path, train_texts: list[str],
                labels: list[str]) -> tuple[PreTrainedModel, PreTrainedTokenizerBase, int]:
    """(model, tokenizer, max_length) for the backbone, with a fresh classification head.

    A pretrained folder brings its own tokenizer (and its normaliser, which `hf_tokenizer` keeps
    after ours) and its encoder weights; the head is new (transformers reports it as missing)."""
    label2id = {lab: i for i, lab in enumerate(labels)}
    id2label = dict(enumerate(labels))
    if backbone is None:
        tokenizer = train_sentencepiece(train_texts, tokenizer_dir, cfg.vocab_size)
        config = AlbertConfig(
            vocab_size=len(tokenizer), embedding_size=cfg.embedding_size, hidden_size=cfg.hidden_size,
            num_hidden_layers=cfg.num_layers, num_attention_heads=cfg.num_heads,
            intermediate_size=cfg.intermediate_size, max_position_embeddings=cfg.max_length,
            hidden_act="gelu_pytorch_tanh",  # ALBERT's tanh GELU ("gelu_new") as one fused kernel
            hidden_dropout_prob=cfg.dropout, attention_probs_dropout_prob=cfg.dropout,
            classifier_dropout_prob=cfg.dropout, pad_token_id=tokenizer.pad_token_id,
            num_labels=len(labels), label2id=label2id, id2label=id2label)
        return AlbertForSequenceClassification(config), tokenizer, cfg.max_length
    try:
        tokenizer = AutoTokenizer.from_pretrained(backbone, local_files_only=True)
        model = AutoModelForSequenceClassification.from_pretrained(
            backbone, num_labels=len(labels), label2id=label2id, id2label=id2label,
            ignore_mismatched_sizes=True, local_files_only=True)
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(backbone, f"not a loadable Hugging Face encoder folder ({exc.__class__.__name__})") from None
    if tokenizer.sep_token_id is None or tokenizer.pad_token_id is None:
        raise InputError(backbone, "its tokenizer has no [SEP] or padding token: cannot pair turns or batch")
    return model, tokenizer, min(cfg.max_length, model.config.max_position_embeddings)


# ---------------------------------------------------------------- scoring

def score(y_true: list[str], y_pred: list[str], labels: list[str]) -> dict[str, Any]:
    """Accuracy, macro-F1, per-class P/R/F1/support and the confusion matrix (rows: gold, in `labels` order)."""
    p, r, f, s = precision_recall_fscore_support(y_true, y_pred, labels=labels, zero_division=0)
    return {
        "accuracy": float(accuracy_score(y_true, y_pred)),
        "macro_f1": float(f1_score(y_true, y_pred, labels=labels, average="macro", zero_division=0)),
        "per_class": {lab: {"precision": float(p[i]), "recall": float(r[i]), "f1": float(f[i]), "support": int(s[i])}
                      for i, lab in enumerate(labels)},
        "confusion_matrix": {"labels": labels,
                             "matrix": confusion_matrix(y_true, y_pred, labels=labels).tolist()},
    }


def baseline_features() -> FeatureUnion:
    """The baseline's text features: TF-IDF word 1-2-grams + char_wb 2-5-grams (unfitted).

    float32: the logistic regression keeps the features' precision, and its Newton-CG products
    over the sparse matrix (most of the fit) take about 40 % less time than in float64 on the
    paper corpus, at the same test accuracy."""
    return FeatureUnion([
        ("word", TfidfVectorizer(ngram_range=(1, 2), sublinear_tf=True, dtype=np.float32)),
        ("char", TfidfVectorizer(analyzer="char_wb", ngram_range=(2, 5), sublinear_tf=True, dtype=np.float32)),
    ])


def baseline_classifier(c: float) -> LogisticRegression:
    """The baseline's multinomial logistic regression (unfitted), inverse regularisation `c`.

    Newton-CG: on the paper corpus's TF-IDF features (about 30,000 columns) it converges in about
    12 iterations, three times faster than lbfgs's 110, to the same optimum within the solvers'
    tolerances (test accuracy within 0.3 points of lbfgs's on three by-session splits)."""
    return LogisticRegression(C=c, solver="newton-cg", max_iter=3000)


def fit_baseline(texts: list[str], labels: list[str], c: float) -> Pipeline:
    """TF-IDF (word 1-2-grams + char_wb 2-5-grams) + logistic regression fitted on (texts, labels)."""
    return make_pipeline(baseline_features(), baseline_classifier(c)).fit(texts, labels)


def train_baseline(train: pd.DataFrame, test: pd.DataFrame, labels: list[str],
                   c: float) -> tuple[dict[str, Any], Pipeline]:
    """`fit_baseline` on the training rows: (its scores on the test rows, the fitted pipeline)."""
    pipe = fit_baseline(train["text"].tolist(), train["label"].tolist(), c)
    result = score(test["label"].tolist(), pipe.predict(test["text"]).tolist(), labels)
    return {"model": "tfidf(word 1-2, char_wb 2-5) + logistic regression", "C": c,
            "n_train": len(train), "n_test": len(test), **result}, pipe


def plot_confusion(matrix: list[list[int]], labels: list[str], path: Path, title: str) -> None:
    """Confusion-matrix heat map as PNG (`core.plotting` style)."""
    cm = np.asarray(matrix)
    size = 2.5 + 0.5 * len(labels)
    fig = new_figure(size, size)
    ax = fig.add_subplot()
    ax.imshow(cm, cmap="Blues")
    ax.set_xticks(range(len(labels)), labels, rotation=60, ha="right")
    ax.set_yticks(range(len(labels)), labels)
    ax.set_xlabel("predicted")
    ax.set_ylabel("gold")
    ax.set_title(title)
    for (i, j), v in np.ndenumerate(cm):
        ax.text(j, i, str(v), ha="center", va="center", fontsize=8,
                color="white" if v > cm.max() / 2 else "black")
    save_png(fig, path)


# ---------------------------------------------------------------- training

@dataclass(frozen=True)
class Encoded:
    """A split tokenised once: token ids right-padded to one width, their lengths and label ids.

    `batch(idx)` cuts the rows `idx` to their longest sequence (dynamic padding), so a batch of
    short utterances costs what its tokens cost, not what the longest training text costs.
    """

    input_ids: torch.Tensor  # (rows, width) int64, padded with the tokenizer's pad id
    lengths: torch.Tensor    # (rows,) int64, tokens before padding
    labels: torch.Tensor     # (rows,) int64
    types: torch.Tensor | None = None  # (rows, width) int64 token type ids (`segment_ids`), or None

    def batch(self, idx: torch.Tensor) -> dict[str, torch.Tensor]:
        """The model inputs (and labels) of rows `idx`, padded to their longest sequence."""
        lengths = self.lengths[idx]
        width = int(lengths.max())
        mask = (torch.arange(width) < lengths[:, None]).long()
        inputs = {"input_ids": self.input_ids[idx, :width], "attention_mask": mask, "labels": self.labels[idx]}
        if self.types is not None:
            inputs["token_type_ids"] = self.types[idx, :width]
        return inputs


def _contexts(df: pd.DataFrame) -> list[str] | None:
    """The previous-turn segment of each row, or None for an utterance-only table."""
    return df["context"].tolist() if "context" in df.columns else None


def encode(df: pd.DataFrame, tokenizer: PreTrainedTokenizerBase, label2id: dict[str, int], max_length: int,
           segments: bool = False, name: str = "rows") -> Encoded:
    """Tokenise the utterances (with the previous turn as the second segment when the table has one) once.

    By `hf_data.tokenise` (a ClassLabel label feature, `Dataset.map` cached by fingerprint: a second
    run on the same rows reads the tokens back; `name` is the split's, for its log line). The model
    inputs are those `DAClassifier` gives the model: the token ids, the attention mask and, with
    `segments`, the token type ids that mark the previous turn (`segment_ids`).
    """
    data = tokenise(df, tokenizer, sorted(label2id, key=label2id.__getitem__), max_length, name)
    tokens = data["input_ids"][:]
    lengths = [len(ids) for ids in tokens]
    ids = np.full((len(lengths), max(lengths, default=1)), tokenizer.pad_token_id, dtype=np.int64)
    for row, row_ids in enumerate(tokens):
        ids[row, :len(row_ids)] = row_ids
    ids = torch.from_numpy(ids)
    return Encoded(ids, torch.tensor(lengths, dtype=torch.int64), torch.tensor(data["label"][:], dtype=torch.int64),
                   segment_ids(ids, tokenizer.sep_token_id) if segments else None)


def bucketed_batches(lengths: torch.Tensor, batch_size: int, window: int, generator: torch.Generator
                     ) -> list[torch.Tensor]:
    """One epoch of row batches: shuffled, length-sorted within windows of `window` batches, batches shuffled.

    Sorting only within a random window keeps batches random while their rows have similar lengths
    (little padding); the final shuffle keeps short and long batches mixed over the epoch. A table
    of fewer than two windows is batched at random: sorting it would order the whole table by
    length, and where length goes with the label (a few fixed phrasings) batches would hold one label.
    """
    order = torch.randperm(len(lengths), generator=generator)
    span = window * batch_size if len(lengths) >= 2 * window * batch_size else batch_size
    batches = []
    for start in range(0, len(order), span):
        chunk = order[start:start + span]
        chunk = chunk[torch.sort(lengths[chunk], stable=True).indices]
        batches += list(torch.split(chunk, batch_size))
    return [batches[i] for i in torch.randperm(len(batches), generator=generator).tolist()]


@torch.inference_mode()
def predict_encoded(model: PreTrainedModel, data: Encoded, batch_size: int) -> np.ndarray:
    """Predicted label ids of every row of `data`, in batches of similar length (eval mode is the caller's)."""
    order = torch.sort(data.lengths, stable=True).indices
    pred = torch.empty(len(order), dtype=torch.int64)
    for idx in torch.split(order, batch_size):
        batch = data.batch(idx)
        batch.pop("labels")
        pred[idx] = model(**batch).logits.argmax(dim=-1)
    return pred.numpy()


@dataclass(frozen=True)
class FitResult:
    """What `fit` did: one history row per validation, the steps run and the best validation's step,
    and the (1-based) epochs these lie in."""

    history: list[dict[str, float]]
    steps: int
    best_step: int
    epochs: int
    best_epoch: int


def fit(model: PreTrainedModel, train: Encoded, val: Encoded, labels: list[str],
        cfg: DATrainConfig) -> FitResult:
    """AdamW + linear warm-up over a step budget; keeps the weights of the best validation score.

    The budget is `min(max_steps, epochs * batches per epoch)`; the warm-up and the linear decay
    span it. Validation macro-F1 (then accuracy) is computed every `eval_every` steps, at least
    once an epoch, and at the last step; training stops after `patience` validations without a
    better score, and the best weights (kept in memory) are restored.
    """
    generator = torch.Generator().manual_seed(cfg.seed)
    steps_per_epoch = -(-len(train.lengths) // cfg.batch_size)
    total = min(cfg.max_steps, cfg.epochs * steps_per_epoch)
    every = min(cfg.eval_every, steps_per_epoch)

    def epoch_of(step: int) -> int:
        return -(-step // steps_per_epoch)

    optimizer = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, fused=True)
    schedule = get_linear_schedule_with_warmup(optimizer, int(cfg.warmup_ratio * total), total)
    val_labels = [labels[i] for i in val.labels.tolist()]
    history: list[dict[str, float]] = []
    best_key, best_state, best_step = None, None, 0
    step, stale, stop, losses = 0, 0, False, []
    with progress_bar(total=total, desc="train-da", unit="batch") as bar:
        model.train()
        while not stop:
            for idx in bucketed_batches(train.lengths, cfg.batch_size, cfg.sort_window, generator):
                loss = model(**train.batch(idx)).loss
                loss.backward()
                torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.max_grad_norm, foreach=True)
                optimizer.step()
                schedule.step()
                optimizer.zero_grad()
                losses.append(loss.item())
                step += 1
                bar.update()
                if step % every == 0 or step == total:
                    model.eval()
                    pred = [labels[i] for i in predict_encoded(model, val, cfg.eval_batch_size)]
                    val_score = score(val_labels, pred, labels)
                    history.append({"step": step, "epoch": epoch_of(step),
                                    "train_loss": float(np.mean(losses)),
                                    "val_accuracy": val_score["accuracy"], "val_macro_f1": val_score["macro_f1"]})
                    losses = []
                    bar.set_postfix(loss=f"{history[-1]['train_loss']:.3f}", val_f1=f"{val_score['macro_f1']:.3f}")
                    key = (val_score["macro_f1"], val_score["accuracy"])
                    if best_key is None or key > best_key:
                        best_key, best_step, stale = key, step, 0
                        best_state = copy.deepcopy(model.state_dict())
                    else:
                        stale += 1
                    model.train()
                stop = step == total or bool(cfg.patience) and stale >= cfg.patience
                if stop:
                    break
    model.load_state_dict(best_state)
    model.eval()
    return FitResult(history, step, best_step, epoch_of(step), epoch_of(best_step))


@dataclass
class TrainResult:
    """What `train_da` saved: its metrics and the trained classifier (in memory, cache off).

    baseline: the fitted TF-IDF pipeline; it expects text normalised by `normaliser` (None: raw
    text), the normaliser the classifier's tokenizer applies itself.
    """

    metrics: dict[str, Any]
    classifier: DAClassifier
    baseline: Pipeline
    normaliser: TextNormaliser | None


def train_da(data: pd.DataFrame, out: str | Path, cfg: DATrainConfig = DATrainConfig(),
             source: object = "<table>", context: dict[str, str | None] | None = None) -> TrainResult:
    """Train and save a DA classifier from a table prepared by `prepare_table`.

    With `context` (the columns `prepare_table` derived the `context` column from) the model reads
    the previous turn as a second segment and the folder records the columns in `context.json`.
    """
    if (context is None) != ("context" not in data.columns):
        raise ValueError("context columns and the table's context column go together")
    out = check_output_dir(out, STAGE)
    backbone = check_backbone(cfg.backbone)
    start = time.perf_counter()
    torch.set_num_threads(cfg.threads)
    set_seed(cfg.seed)
    normaliser = TextNormaliser() if cfg.normalise else None
    parts = {name: data.loc[data["split"] == name].reset_index(drop=True) for name in SPLITS}
    # the texts as the tokenizer's normaliser leaves them: for the SentencePiece model and the baseline
    normalised = {name: part.assign(text=part["text"].map(normaliser)) if normaliser is not None else part
                  for name, part in parts.items()}
    if not normalised["train"]["text"].str.contains(r"\w\w", regex=True).any():
        raise InputError(source, "no training text holds a word of two or more letters (after normalisation): "
                                 "nothing to tokenise")
    labels = sorted(data["label"].unique())
    with staged_dir(out, STAGE) as tmp:
        model, base, max_length = build_model(cfg, backbone, tmp, normalised["train"]["text"].tolist(), labels)
        # the previous turn gets token type 1 where the model has a second token type
        segments = context is not None and cfg.segment_ids and getattr(model.config, "type_vocab_size", 1) > 1
        if context is not None:
            context = {**context, "segment_ids": segments}
        tokenizer = hf_tokenizer(base, normaliser, max_length, segments)
        classifier = DAClassifier(model, tokenizer, max_length, batch_size=cfg.eval_batch_size, cache_size=0,
                                  context=context)
        label2id = model.config.label2id
        fitted = fit(model, encode(parts["train"], tokenizer, label2id, max_length, segments, "train"),
                     encode(parts["val"], tokenizer, label2id, max_length, segments, "val"), labels, cfg)
        label_ids = {name: np.array([label2id[lab] for lab in parts[name]["label"]]) for name in ("val", "test")}
        logits = {name: classifier.logits(parts[name]["text"].tolist(), _contexts(parts[name]))
                  for name in ("val", "test")}
        test_score, val_score = (score(parts[name]["label"].tolist(), [labels[i] for i in logits[name].argmax(axis=1)],
                                       labels) for name in ("test", "val"))
        calibration = calibration_report(logits["val"], label_ids["val"], logits["test"], label_ids["test"],
                                         cfg.ece_bins, cfg.confidence_edges)
        classifier.temperature = calibration["temperature"]
        baseline, baseline_pipe = train_baseline(normalised["train"], normalised["test"], labels, cfg.baseline_c)
        majority = parts["train"]["label"].value_counts().idxmax()
        metrics = {
            "data": str(source), "provenance": read_provenance(source) if isinstance(source, (str, Path)) else None,
            "split_protocol": data.attrs.get(SPLIT_PROTOCOL, "the table's split column"),
            "backbone": cfg.backbone, "normalised": normaliser is not None, "context": context,
            "labels": labels, "vocab_size": len(tokenizer),
            "n_train": len(parts["train"]), "n_train_augmented": int(parts["train"]["augmented"].sum()),
            "n_val": len(parts["val"]), "n_test": len(parts["test"]),
            "epochs": fitted.epochs, "best_epoch": fitted.best_epoch,
            "steps": fitted.steps, "best_step": fitted.best_step,
            "wall_time_s": round(time.perf_counter() - start, 2),
            **test_score,
            "val": {k: val_score[k] for k in ("accuracy", "macro_f1")},
            "calibration": calibration,
            "baseline": {k: baseline[k] for k in ("accuracy", "macro_f1")},
            "majority_class": {"label": majority,
                               "accuracy": float((parts["test"]["label"] == majority).mean())},
            "history": fitted.history, "config": dataclasses.asdict(cfg),
        }
        model.save_pretrained(tmp, safe_serialization=True)
        tokenizer.save_pretrained(tmp)
        if context is not None:
            (tmp / CONTEXT_FILE).write_text(json.dumps(context, indent=2) + "\n", encoding="utf-8")
        (tmp / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
        (tmp / "baseline.json").write_text(json.dumps(baseline, indent=2) + "\n", encoding="utf-8")
        (tmp / CARD_FILE).write_text(model_card(metrics), encoding="utf-8")
        plot_confusion(test_score["confusion_matrix"]["matrix"], labels, tmp / "confusion_matrix.png",
                       f"DA test confusion (accuracy {test_score['accuracy']:.3f})")
        plot_reliability(logits["test"], label_ids["test"], calibration["temperature"], cfg.ece_bins,
                         tmp / "reliability.png")
    return TrainResult(metrics, classifier, baseline_pipe, normaliser)


def run(args: argparse.Namespace) -> int:
    hf_logging.disable_progress_bar()  # its shard-writing bar would put carriage-return frames into logs
    cfg = load_settings(DATrainConfig, args)
    check_output_dir(args.out, STAGE)
    if (args.dialogue_col is None) != (args.order_col is None):
        raise InputError("command line", "--dialogue-col and --order-col go together")
    if args.context_label and args.dialogue_col is None:
        raise InputError("command line", "--context-label needs --dialogue-col and --order-col")
    context = None if args.dialogue_col is None else {
        "dialogue_col": args.dialogue_col, "order_col": args.order_col, "speaker_col": args.speaker_col,
        "label_col": args.label_col if args.context_label else None}
    table = prepare_table(read_text_table(args.data), args.data, args.text_col, args.label_col,
                          args.split_col, cfg.val, cfg.test, cfg.seed, context)
    metrics = train_da(table, args.out, cfg, source=args.data, context=context).metrics
    log.info("trained DA classifier on %d rows (%d steps in %d epochs, best step %d, %.1f s): test accuracy %.3f, "
             "macro-F1 %.3f; baseline accuracy %.3f, macro-F1 %.3f; temperature %.2f, test ECE %.3f -> %.3f -> %s",
             metrics["n_train"], metrics["steps"], metrics["epochs"], metrics["best_step"], metrics["wall_time_s"],
             metrics["accuracy"], metrics["macro_f1"], metrics["baseline"]["accuracy"], metrics["baseline"]["macro_f1"],
             metrics["calibration"]["temperature"], metrics["calibration"]["test_ece_before"],
             metrics["calibration"]["test_ece_after"], args.out)
    return 0
