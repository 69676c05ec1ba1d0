"""Split `da_examples` into train/val/test (80/10/10 by default), stratified by label.

By default rows are split with scikit-learn's stratified `train_test_split`
(labels rarer than `MIN_STRATUM` rows are pooled into one stratum so rare tags
cannot break stratification). With `--by-session` whole recording sessions go
to one side, so no speaker or dialogue appears in two splits: scikit-learn's
`StratifiedGroupKFold` when there are enough sessions for the fold layout, else
`GroupShuffleSplit`. The output is the same table with `split` filled, written
to `OUT/split.parquet`.
"""

from __future__ import annotations

import argparse
import logging
import math
import warnings
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from sklearn.model_selection import (
    GroupShuffleSplit,
    StratifiedGroupKFold,
    train_test_split,
)

from corpus_tools.core import tables
from corpus_tools.core.errors import InputError

log = logging.getLogger(__name__)

SPLITS = ("train", "val", "test")
OUTPUT_NAME = "split.parquet"
#: labels with fewer rows than this share one stratum
MIN_STRATUM = 3
_RARE = "\x00rare"


def _check_fractions(val: float, test: float, source: object) -> None:
    if not (0 < val < 1 and 0 < test < 1 and val + test < 1):
        raise InputError(source, f"val={val} and test={test} must lie in (0, 1) with val + test < 1")


def _strata(labels: np.ndarray, test_size: float) -> np.ndarray | None:
    """Labels to stratify on (rare ones pooled), or None where scikit-learn could not stratify."""
    counts = Counter(labels.tolist())
    strata = np.array([lab if counts[lab] >= MIN_STRATUM else _RARE for lab in labels], dtype=object)
    pooled = Counter(strata.tolist())
    n_test = math.ceil(test_size * len(labels))
    if min(pooled.values()) < 2 or n_test < len(pooled) or len(labels) - n_test < len(pooled):
        return None
    return strata


def _two_way(idx: np.ndarray, labels: np.ndarray, test_size: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    strata = _strata(labels[idx], test_size)
    if strata is None:
        log.warning("too few rows per label to stratify %d rows; splitting them unstratified", len(idx))
    return train_test_split(idx, test_size=test_size, random_state=seed, shuffle=True, stratify=strata)


def stratified_split(labels: Sequence[str], val: float = 0.1, test: float = 0.1, seed: int = 0,
                     source: object = "<table>") -> np.ndarray:
    """Split name (train/val/test) per row, stratified by label; seeded."""
    _check_fractions(val, test, source)
    y = np.asarray(labels, dtype=object)
    n = len(y)
    if n < 3:
        raise InputError(source, f"too few rows ({n}) for a train/val/test split")
    idx = np.arange(n)
    train_idx, hold_idx = _two_way(idx, y, val + test, seed)
    if len(hold_idx) < 2:
        raise InputError(source, f"too few rows ({n}) for a train/val/test split with val={val} test={test}")
    val_idx, test_idx = _two_way(hold_idx, y, test / (val + test), seed)
    out = np.empty(n, dtype=object)
    out[train_idx], out[val_idx], out[test_idx] = "train", "val", "test"
    return out


def _fold_layout(val: float, test: float) -> tuple[int, int, int]:
    """(number of folds, folds for test, folds for val) approximating the fractions."""
    unit = min(val, test)
    k = max(3, round(1 / unit))
    n_test, n_val = max(1, round(test / unit)), max(1, round(val / unit))
    return k, n_test, n_val


def session_split(labels: Sequence[str], groups: Sequence[str], val: float = 0.1, test: float = 0.1,
                  seed: int = 0, source: object = "<table>") -> np.ndarray:
    """Split name per row such that every group (session) lies on one side only; seeded."""
    _check_fractions(val, test, source)
    y = np.asarray(labels, dtype=object)
    g = np.asarray(groups, dtype=object)
    n_groups = len(set(g.tolist()))
    if n_groups < 3:
        raise InputError(source, f"a by-session split needs at least 3 sessions, found {n_groups}")
    k, n_test, n_val = _fold_layout(val, test)
    out = np.full(len(y), "train", dtype=object)
    if n_groups >= k and n_test + n_val < k:
        cv = StratifiedGroupKFold(n_splits=k, shuffle=True, random_state=seed)
        with warnings.catch_warnings():  # "least populated class has fewer members than n_splits"
            warnings.simplefilter("ignore", UserWarning)
            folds = [held for _, held in cv.split(np.zeros(len(y)), y, g)]
        for i, held in enumerate(folds[:n_test + n_val]):
            out[held] = "test" if i < n_test else "val"
        return out
    rest, test_idx = next(GroupShuffleSplit(n_splits=1, test_size=test, random_state=seed)
                          .split(y, y, g))
    sub_train, sub_val = next(GroupShuffleSplit(n_splits=1, test_size=val / (1 - test), random_state=seed)
                              .split(rest, y[rest], g[rest]))
    out[test_idx] = "test"
    out[rest[sub_val]] = "val"
    return out


def split_examples(df: pd.DataFrame, val: float = 0.1, test: float = 0.1, seed: int = 0,
                   by_session: bool = False, source: object = "<table>") -> pd.DataFrame:
    """Return a copy of the unaugmented `da_examples` table with its `split` column filled."""
    if len(df) == 0:
        raise InputError(source, "da_examples table is empty")
    if "augmented" in df and df["augmented"].fillna(False).astype(bool).any():
        raise InputError(source, "table already holds augmented rows; split the table before augmenting it")
    if df["label"].isna().any() or df["text"].isna().any():
        raise InputError(source, "rows without text or label")
    if by_session:
        if df["session_id"].isna().any():
            raise InputError(source, "rows without session_id cannot be split by session")
        splits = session_split(df["label"], df["session_id"], val, test, seed, source)
    else:
        splits = stratified_split(df["label"], val, test, seed, source)
    counts = Counter(splits.tolist())
    if any(counts[s] == 0 for s in SPLITS):
        raise InputError(source, f"too few rows or sessions for a train/val/test split: {dict(counts)}")
    out = df.copy()
    out["split"] = splits
    return out


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, type=Path, help="da_examples.parquet (from `parse`)")
    parser.add_argument("--out", required=True, type=Path, help=f"output folder; writes {OUTPUT_NAME}")
    parser.add_argument("--by-session", action="store_true", help="keep each session on one side")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--val", type=float, default=0.1, help="validation fraction (default 0.1)")
    parser.add_argument("--test", type=float, default=0.1, help="test fraction (default 0.1)")


def run(args: argparse.Namespace) -> int:
    df = tables.read_df(args.data, "da_examples")
    out = split_examples(df, args.val, args.test, args.seed, args.by_session, source=args.data)
    target = args.out / OUTPUT_NAME
    tables.write_df(out, "da_examples", target)
    counts = out["split"].value_counts()
    log.info("split %d rows %s(%s): train %d, val %d, test %d -> %s", len(out),
             "by session " if args.by_session else "", f"seed {args.seed}",
             counts.get("train", 0), counts.get("val", 0), counts.get("test", 0), target)
    return 0
