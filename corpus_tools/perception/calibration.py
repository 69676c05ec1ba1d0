"""Calibration of a classifier's confidence: temperature scaling, ECE, confidence buckets, plot.

Temperature scaling (Guo et al. 2017) divides the logits by one scalar T > 0 fitted on held-out
rows by minimising their negative log-likelihood; the predicted label is unchanged, only the
probabilities move. `train-da` fits T on the validation split, stores it in metrics.json and
reports the test split's expected calibration error (ECE) before and after, plus the bucket
table (share of rows and accuracy per confidence bucket) that a perception-noise model reads.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.special import log_softmax, softmax

from corpus_tools.core.plotting import new_figure, save_png
from corpus_tools.core.spec import confidence_buckets

#: Search range of log T (T from about 0.05 to 20).
LOG_T_BOUNDS = (-3.0, 3.0)


def nll(logits: np.ndarray, labels: np.ndarray, temperature: float = 1.0) -> float:
    """Mean negative log-likelihood of `labels` (class ids) under softmax(logits / T)."""
    logp = log_softmax(np.asarray(logits, np.float64) / temperature, axis=1)
    return float(-logp[np.arange(len(labels)), labels].mean())


def fit_temperature(logits: np.ndarray, labels: np.ndarray) -> float:
    """The T minimising `nll` on (logits, labels), searched over log T (bounded); 1.0 for no rows."""
    if len(labels) == 0:
        return 1.0
    res = minimize_scalar(lambda log_t: nll(logits, labels, float(np.exp(log_t))),
                          bounds=LOG_T_BOUNDS, method="bounded", options={"xatol": 1e-4})
    return float(np.exp(res.x))


def probabilities(logits: np.ndarray, temperature: float = 1.0) -> np.ndarray:
    """softmax(logits / T) per row."""
    return softmax(np.asarray(logits, np.float64) / temperature, axis=1)


def _bins(confidence: np.ndarray, bins: int) -> np.ndarray:
    """Bin index of each confidence in `bins` equal-width bins (lo, hi]; 0 falls in the first."""
    return np.clip(np.ceil(confidence * bins).astype(int) - 1, 0, bins - 1)


def ece(confidence: np.ndarray, correct: np.ndarray, bins: int = 15) -> float:
    """Expected calibration error: sum over bins of (rows in bin / rows) * |accuracy - mean confidence|."""
    confidence, correct = np.asarray(confidence, float), np.asarray(correct, float)
    if len(confidence) == 0:
        return 0.0
    idx = _bins(confidence, bins)
    total = 0.0
    for b in np.unique(idx):
        m = idx == b
        total += m.mean() * abs(correct[m].mean() - confidence[m].mean())
    return float(total)


def bucket_table(confidence: np.ndarray, correct: np.ndarray, edges: tuple[float, ...]) -> list[dict[str, Any]]:
    """One row per confidence bucket [low, high) (the last closed at 1): share of rows, rows, accuracy
    and mean confidence (None where the bucket is empty); shares sum to 1 for any rows."""
    confidence, correct = np.asarray(confidence, float), np.asarray(correct, bool)
    bounds = [0.0, *edges, 1.0]
    idx = confidence_buckets(confidence, edges)
    n = max(len(confidence), 1)
    rows = []
    for b, (low, high) in enumerate(zip(bounds[:-1], bounds[1:])):
        m = idx == b
        rows.append({"low": low, "high": high, "n": int(m.sum()), "share": float(m.sum() / n),
                     "accuracy": float(correct[m].mean()) if m.any() else None,
                     "mean_confidence": float(confidence[m].mean()) if m.any() else None})
    return rows


def calibration_report(val_logits: np.ndarray, val_labels: np.ndarray, test_logits: np.ndarray,
                       test_labels: np.ndarray, bins: int, edges: tuple[float, ...]) -> dict[str, Any]:
    """T fitted on validation; NLL (validation) and ECE (test) before and after; the test bucket table."""
    temperature = fit_temperature(val_logits, val_labels)
    before, after = probabilities(test_logits), probabilities(test_logits, temperature)
    correct = before.argmax(axis=1) == test_labels
    return {
        "method": "temperature scaling (one scalar fitted on the validation split by NLL)",
        "temperature": temperature,
        "val_nll_before": nll(val_logits, val_labels), "val_nll_after": nll(val_logits, val_labels, temperature),
        "ece_bins": bins,
        "test_ece_before": ece(before.max(axis=1), correct, bins),
        "test_ece_after": ece(after.max(axis=1), correct, bins),
        "confidence_buckets": bucket_table(after.max(axis=1), correct, edges),
    }


def plot_reliability(test_logits: np.ndarray, test_labels: np.ndarray, temperature: float, bins: int,
                     path: Path) -> None:
    """Reliability diagram (accuracy per confidence bin, before and after scaling) as PNG."""
    fig = new_figure(5, 5)
    ax = fig.add_subplot()
    ax.plot([0, 1], [0, 1], color="grey", linestyle=":", label="perfect calibration")
    for name, t in (("before", 1.0), (f"after (T = {temperature:.2f})", temperature)):
        proba = probabilities(test_logits, t)
        conf, correct = proba.max(axis=1), proba.argmax(axis=1) == test_labels
        idx = _bins(conf, bins)
        used = np.unique(idx)
        ax.plot([conf[idx == b].mean() for b in used], [correct[idx == b].mean() for b in used], marker="o",
                label=f"{name}: ECE {ece(conf, correct, bins):.3f}")
    ax.set_xlabel("confidence (max probability)")
    ax.set_ylabel("accuracy")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_title("DA classifier reliability (test split)")
    ax.legend(loc="upper left")
    save_png(fig, path)
