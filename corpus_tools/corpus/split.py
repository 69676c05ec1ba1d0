"""The corpus's one held-out split: sessions to train/val/test, and `da_examples` rows accordingly.

Every stage that holds data out reads the same session split (`session_split.parquet`), made by
`session_splits` alone, so a held-out figure is honest. The DA rows follow the `session` protocol
(default: a row takes its session's split) or the paper's `random` one (80/10/10 of rows,
stratified by label, the `test` sessions left out). The stage publishes the folder OUT holding
`split.parquet` and `session_split.parquet` (`tables.staged_dir`: both or neither, one rename);
docs/ARCHITECTURE.md, "The one held-out split".
"""

from __future__ import annotations

import argparse
import logging
import math
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from corpus_tools.core import tables
from corpus_tools.core.config import load_settings
from corpus_tools.core.errors import InputError
from corpus_tools.corpus.settings import PROTOCOLS, SplitConfig

log = logging.getLogger(__name__)

SPLITS = ("train", "val", "test")
STAGE = "split"
OUTPUT_NAME = "split.parquet"
SESSION_SPLIT_NAME = "session_split.parquet"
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
    # imported here: every stage that reads a session split imports this module, only `split` cuts one
    from sklearn.model_selection import train_test_split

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


def split_examples(df: pd.DataFrame, val: float = 0.1, test: float = 0.1, seed: int = 0,
                   source: object = "<table>") -> pd.DataFrame:
    """A copy of the unaugmented `da_examples` table with `split` filled row by row, stratified by label."""
    if len(df) == 0:
        raise InputError(source, "da_examples table is empty")
    if "augmented" in df and df["augmented"].fillna(False).astype(bool).any():
        raise InputError(source, "table already holds augmented rows; split the table before augmenting it")
    if df["label"].isna().any() or df["text"].isna().any():
        raise InputError(source, "rows without text or label")
    splits = stratified_split(df["label"], val, test, seed, source)
    counts = Counter(splits.tolist())
    if any(counts[s] == 0 for s in SPLITS):
        raise InputError(source, f"too few rows or sessions for a train/val/test split: {dict(counts)}")
    out = df.copy()
    out["split"] = splits
    return out


def session_splits(session_ids: Sequence[str], val: float = 0.1, test: float = 0.1, seed: int = 0,
                   source: object = "<table>") -> pd.DataFrame:
    """The session split: (session_id, split) for every distinct id, sorted by id; seeded.

    A seeded permutation of the sorted ids; the first round(test * n) sessions
    (at least one) are `test`, the next round(val * n) (at least one) `val`.
    """
    _check_fractions(val, test, source)
    ids = sorted({str(s) for s in session_ids})
    if len(ids) < 3:
        raise InputError(source, f"a session split needs at least 3 sessions, found {len(ids)}")
    order = np.random.default_rng(seed).permutation(len(ids))
    n_test = max(1, round(test * len(ids)))
    n_val = max(1, round(val * len(ids)))
    if n_test + n_val >= len(ids):
        raise InputError(source, f"{len(ids)} sessions leave none for training with val={val} test={test}")
    split = np.full(len(ids), "train", dtype=object)
    split[order[:n_test]] = "test"
    split[order[n_test:n_test + n_val]] = "val"
    return pd.DataFrame({"session_id": ids, "split": split.astype(str)})


def read_session_split(path: str | Path) -> pd.DataFrame:
    """A `session_split.parquet` table; InputError unless every split value is known."""
    df = tables.read_df(path, "session_split")
    bad = sorted(set(df["split"].dropna()) - set(SPLITS))
    if bad or df["split"].isna().any() or df["session_id"].duplicated().any():
        raise InputError(path, f"not a session split (unknown splits {bad}, missing or duplicate sessions)")
    return df


def sessions_of(split: pd.DataFrame, *names: str) -> set[str]:
    """Session ids whose split is one of `names`."""
    return set(split.loc[split["split"].isin(names), "session_id"].astype(str))


def load_or_make_split(path: Path | None, session_ids: Sequence[str], source: object) -> pd.DataFrame:
    """The split in `path`, checked to cover `session_ids`; without a path, the default `session_splits`."""
    if path is None:
        log.info("no --splits file: using the default session split (seed 0, val 0.1, test 0.1)")
        return session_splits(session_ids, source=source)
    split = read_session_split(path)
    missing = sorted({str(s) for s in session_ids} - set(split["session_id"]))
    if missing:
        raise InputError(path, f"sessions missing from the split: {missing[:5]}")
    return split


def split_by_protocol(df: pd.DataFrame, sessions: pd.DataFrame, protocol: str, seed: int = 0,
                      val: float = 0.1, test: float = 0.1, source: object = "<table>") -> pd.DataFrame:
    """`da_examples` rows with `split` filled by `protocol` (see the module docstring)."""
    if protocol not in PROTOCOLS:
        raise InputError(source, f"unknown split protocol {protocol!r} (one of {PROTOCOLS})")
    if df["session_id"].isna().any():
        raise InputError(source, "rows without session_id cannot follow the session split")
    of_row = df["session_id"].astype(str).map(dict(zip(sessions["session_id"], sessions["split"], strict=True)))
    if of_row.isna().any():
        raise InputError(source, f"sessions missing from the split: {sorted(set(df['session_id'][of_row.isna()]))[:5]}")
    if protocol == "session":
        out = df.copy()
        out["split"] = of_row.to_numpy()
        return out
    kept = df[(of_row != "test").to_numpy()]
    log.info("random protocol: %d rows of held-out sessions left out", len(df) - len(kept))
    return split_examples(kept.reset_index(drop=True), val, test, seed, source=source)


def run(args: argparse.Namespace) -> int:
    cfg = load_settings(SplitConfig, args)
    tables.check_output_dir(args.out, STAGE)
    if args.out.resolve() in args.data.resolve().parents:
        raise InputError(args.out, f"the output folder holds the input {args.data}; choose another --out")
    df = tables.read_df(args.data, "da_examples")
    if len(df) == 0:
        raise InputError(args.data, "da_examples table is empty")
    if df["session_id"].isna().any():
        raise InputError(args.data, "rows without session_id")
    sessions = session_splits(df["session_id"], cfg.val, cfg.test, cfg.seed, source=args.data)
    out = split_by_protocol(df, sessions, cfg.protocol, cfg.seed, cfg.val, cfg.test, source=args.data)
    with tables.staged_dir(args.out, STAGE) as tmp:  # both tables or neither, never beside an older run's
        tables.write_df(sessions, "session_split", tmp / SESSION_SPLIT_NAME)
        tables.write_df(out, "da_examples", tmp / OUTPUT_NAME, provenance=tables.read_provenance(args.data))
    target = args.out / OUTPUT_NAME
    counts = out["split"].value_counts()
    n_sessions = sessions["split"].value_counts()
    log.info("session split (seed %d): train %d, val %d, test %d sessions; DA rows (%s protocol): "
             "train %d, val %d, test %d -> %s", cfg.seed, n_sessions.get("train", 0), n_sessions.get("val", 0),
             n_sessions.get("test", 0), cfg.protocol, counts.get("train", 0), counts.get("val", 0),
             counts.get("test", 0), target)
    return 0
