"""Benchmark the DA classifier: train-da wall time, test accuracy vs the TF-IDF baseline, prediction speed.

    python benchmarks/bench_da.py --data data/processed/paper/augmented.parquet [--epochs N] [--out DIR]

Trains with one torch thread (the CI setting), then measures single-utterance
prediction latency (median and 90th percentile over 200 calls on distinct test
utterances, cache disabled) and batch throughput (all test utterances, batches
of 64, cache disabled). Also scores the hand-written ASR-like utterances in
tests/data/asr_like_utterances.csv where the model knows their labels.
Targets: train-da under 5 minutes on about 7,600 rows; latency under 5 ms.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from corpus_tools.da_classifier import DATrainConfig, prepare_table, train_da  # noqa: E402
from corpus_tools.predict import DAClassifier, read_text_table  # noqa: E402

ASR_CSV = REPO / "tests" / "data" / "asr_like_utterances.csv"
TRAIN_TARGET_S = 300.0
LATENCY_TARGET_MS = 5.0


def latency_ms(clf: DAClassifier, texts: list[str], calls: int = 200) -> tuple[float, float]:
    """(median, 90th percentile) milliseconds of one `predict([text])` call."""
    for text in texts[:10]:
        clf.predict([text])
    times = []
    for i in range(calls):
        start = time.perf_counter()
        clf.predict([texts[i % len(texts)]])
        times.append((time.perf_counter() - start) * 1000)
    times.sort()
    return statistics.median(times), times[int(0.9 * len(times))]


def throughput(clf: DAClassifier, texts: list[str], min_texts: int = 2000) -> float:
    """Utterances per second of batched prediction."""
    batch = (texts * (min_texts // max(len(texts), 1) + 1))[:max(min_texts, len(texts))]
    start = time.perf_counter()
    clf.predict_proba(batch)
    return len(batch) / (time.perf_counter() - start)


def asr_accuracy(clf: DAClassifier) -> tuple[float, int] | None:
    """Accuracy on the ASR-like utterances whose label the model knows, and their count."""
    if not ASR_CSV.is_file():
        return None
    df = read_text_table(ASR_CSV)
    df = df[df["label"].isin(clf.labels)]
    if df.empty:
        return None
    pred = clf.predict(df["text"].tolist())
    return float((df["label"].to_numpy() == pred).mean()), len(df)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, type=Path, help="da_examples-like table (Parquet or CSV)")
    ap.add_argument("--epochs", type=int, help="override DATrainConfig.epochs")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, help="keep the model here (default: a temporary folder)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)

    cfg = dataclasses.replace(DATrainConfig(threads=1, seed=args.seed),
                              **({"epochs": args.epochs} if args.epochs else {}))
    table = prepare_table(read_text_table(args.data), args.data, seed=cfg.seed)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp) / "model"
        start = time.perf_counter()
        result = train_da(table, out, cfg, source=args.data)
        train_s = time.perf_counter() - start
        clf = DAClassifier.load(out, cache_size=0, threads=1)
        test_texts = table.loc[table["split"] == "test", "text"].tolist()
        med, p90 = latency_ms(clf, test_texts)
        rate = throughput(clf, test_texts)
        asr = asr_accuracy(clf)
    m = result.metrics
    rows = [
        ("rows (train incl. augmented / val / test)",
         f"{m['n_train']} ({m['n_train_augmented']} aug) / {m['n_val']} / {m['n_test']}", ""),
        ("train-da wall time, 1 thread", f"{train_s:.1f} s ({m['epochs']} epochs, best {m['best_epoch']})",
         "ok" if train_s < TRAIN_TARGET_S else f"over {TRAIN_TARGET_S:.0f} s"),
        ("test accuracy / macro-F1 (ALBERT tiny)", f"{m['accuracy']:.4f} / {m['macro_f1']:.4f}", ""),
        ("test accuracy / macro-F1 (TF-IDF + LR)",
         f"{m['baseline']['accuracy']:.4f} / {m['baseline']['macro_f1']:.4f}", ""),
        ("majority-class test accuracy", f"{m['majority_class']['accuracy']:.4f}", ""),
        ("latency, 1 utterance (median / p90)", f"{med:.2f} / {p90:.2f} ms",
         "ok" if med < LATENCY_TARGET_MS else f"over {LATENCY_TARGET_MS} ms"),
        ("batch throughput (batches of 64)", f"{rate:,.0f} utt/s", ""),
    ]
    if asr is not None:
        rows.append(("ASR-like hand-written utterances", f"accuracy {asr[0]:.3f} on {asr[1]}", ""))
    width = max(len(r[0]) for r in rows)
    print(f"DA classifier benchmark on {args.data}")
    for name, value, verdict in rows:
        print(f"  {name:<{width}}  {value:<34} {verdict}")


if __name__ == "__main__":
    main()
