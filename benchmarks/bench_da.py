"""Benchmark the DA classifier: train-da wall time vs an earlier revision, accuracy vs TF-IDF, robustness, speed.

    python benchmarks/bench_da.py --data data/processed/paper/da_train.parquet [--baseline-rev REV]
                                  [--seeds 0 1 2] [--epochs N] [--out DIR]
                                  [--no-ablation] [--no-normalise] [--by-session]

First the speed comparison: `train_da` of this checkout and of `--baseline-rev`
(default d48641b, the fixed-epoch loop over randomly padded batches; its
`corpus_tools` is taken with `git archive` into a temporary folder; `none`
skips it) train on the same table with each of `--seeds`, alternately, each in
a fresh interpreter with one torch thread (pin the benchmark to one core, e.g. with
`taskset -c 1`, so both run alike); the table gives both wall
times and CPU times (the CPU time is less disturbed by other jobs on the
machine), their ratio, and both test accuracies and macro-F1. Targets: ours
at most 60 s, and test accuracy at most 0.5 points below the baseline's (mean
over the seeds).

Then it trains with one torch thread (the CI setting) on the table as given (training
split with its augmented rows), and measures single-utterance prediction
latency (median and 90th percentile over 200 calls on distinct test
utterances, cache disabled) and batch throughput (all test utterances, batches
of 64, cache disabled). Both the ALBERT model and the TF-IDF baseline are
scored on the synthetic test split and on the hand-written ASR-like
utterances of tests/data/asr_like_utterances.csv (lower-case, unpunctuated,
disfluent; only those whose label the model knows), next to the majority-class
accuracy there; the TF-IDF baseline is also fitted on the raw (unnormalised)
texts for reference. The ablation trains again on the same split without the
augmented rows, to show what augmentation does; `--by-session` also trains on
the non-augmented rows re-split by session (no session on both sides), beside
the seed paper's random split. The ASR-like set is small:
one utterance is about 2.3 points of accuracy.
Targets: latency under 5 ms.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from corpus_tools.corpus.split import session_splits, split_by_protocol  # noqa: E402
from corpus_tools.perception.classifier import DAClassifier, read_text_table  # noqa: E402
from corpus_tools.perception.train_da import (  # noqa: E402
    DATrainConfig,
    TrainResult,
    fit_baseline,
    prepare_table,
    train_da,
)

ASR_CSV = REPO / "tests" / "data" / "asr_like_utterances.csv"
TRAIN_TARGET_S = 60.0
ACCURACY_TOLERANCE = 0.005
LATENCY_TARGET_MS = 5.0
BASELINE_REV = "d48641b"
#: Run in a fresh interpreter with PYTHONPATH at a checkout: train_da on argv[1] with seed argv[2].
WORKER = """
import json, sys, tempfile, time
from pathlib import Path
from corpus_tools.perception.classifier import read_text_table
from corpus_tools.perception.train_da import DATrainConfig, prepare_table, train_da
data, seed = Path(sys.argv[1]), int(sys.argv[2])
cfg = DATrainConfig(threads=1, seed=seed)
table = prepare_table(read_text_table(data), data, seed=cfg.seed)
with tempfile.TemporaryDirectory() as tmp:
    wall, cpu = time.perf_counter(), time.process_time()
    m = train_da(table, Path(tmp) / "model", cfg, source=data).metrics
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
print(json.dumps({"wall_s": wall, "cpu_s": cpu, "accuracy": m["accuracy"], "macro_f1": m["macro_f1"],
                  "epochs": m["epochs"], "steps": m.get("steps")}))
"""


def checkout(rev: str, folder: Path) -> Path:
    """`corpus_tools` of git revision `rev` of this repository, extracted under `folder`."""
    archive = subprocess.run(["git", "-C", str(REPO), "archive", rev, "corpus_tools"], capture_output=True, check=True)
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive.stdout, check=True)
    return folder


def timed_train(src: Path, data: Path, seed: int) -> dict[str, float]:
    """`WORKER` on the code under `src`: wall and CPU seconds of train_da, test accuracy and macro-F1."""
    env = {**os.environ, "PYTHONPATH": str(src), "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}
    done = subprocess.run([sys.executable, "-c", WORKER, str(data.resolve()), str(seed)], env=env, cwd=src,
                          capture_output=True, text=True, check=True)  # cwd: `-c` puts it first on sys.path
    return json.loads(done.stdout.strip().splitlines()[-1])


def compare(data: Path, rev: str, seeds: list[int]) -> None:
    """Print train_da of this checkout vs `rev`, seed by seed (alternating), and the targets' verdicts."""
    with tempfile.TemporaryDirectory() as tmp:
        old_src = checkout(rev, Path(tmp))
        runs = [(seed, timed_train(old_src, data, seed), timed_train(REPO, data, seed)) for seed in seeds]
    print(f"train-da on {data}, one torch thread: this checkout vs {rev}")
    print(f"  {'seed':>4}  {'wall s (' + rev + ' / ours)':>24}  {'CPU s':>15}  {'speed-up wall / CPU':>19}  "
          f"{'test accuracy':>15}  {'macro-F1':>15}")
    for seed, old, new in runs:
        print(f"  {seed:>4}  {old['wall_s']:>10.1f} / {new['wall_s']:<11.1f}  "
              f"{old['cpu_s']:>6.1f} / {new['cpu_s']:<6.1f}  "
              f"{old['wall_s'] / new['wall_s']:>9.2f} / {old['cpu_s'] / new['cpu_s']:<7.2f}  "
              f"{old['accuracy']:.4f} / {new['accuracy']:.4f}  {old['macro_f1']:.4f} / {new['macro_f1']:.4f}")
    slowest = max(new["wall_s"] for _, _, new in runs)
    gap = statistics.mean(new["accuracy"] - old["accuracy"] for _, old, new in runs)
    print(f"  ours at most {slowest:.1f} s: {'ok' if slowest <= TRAIN_TARGET_S else 'over'} "
          f"the {TRAIN_TARGET_S:.0f} s target; mean test accuracy ours - {rev}: {100 * gap:+.2f} points "
          f"({'ok' if gap >= -ACCURACY_TOLERANCE else 'below'} the "
          f"{100 * ACCURACY_TOLERANCE:.1f}-point tolerance)")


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


def asr_table(labels: tuple[str, ...]) -> pd.DataFrame:
    """The ASR-like utterances whose label is one of `labels` (empty when the file is missing)."""
    if not ASR_CSV.is_file():
        return pd.DataFrame(columns=["text", "label"])
    df = read_text_table(ASR_CSV)
    return df[df["label"].isin(labels)].reset_index(drop=True)


def accuracy(gold: pd.Series, pred: list[str]) -> float:
    return float((gold.to_numpy() == np.asarray(pred)).mean()) if len(gold) else float("nan")


def robustness(result: TrainResult, asr: pd.DataFrame) -> dict[str, float]:
    """ASR-like accuracy of the trained ALBERT model and of its TF-IDF baseline (same normalisation)."""
    norm = result.normaliser or (lambda t: t)
    return {"albert": accuracy(asr["label"], result.classifier.predict(asr["text"].tolist())),
            "tfidf": accuracy(asr["label"], result.baseline.predict([norm(t) for t in asr["text"]]).tolist())}


def raw_tfidf(table: pd.DataFrame, asr: pd.DataFrame, c: float) -> tuple[float, float]:
    """(test, ASR-like) accuracy of the TF-IDF baseline fitted on the unnormalised training texts."""
    train, test = table[table["split"] == "train"], table[table["split"] == "test"]
    pipe = fit_baseline(train["text"].tolist(), train["label"].tolist(), c)
    return (accuracy(test["label"], pipe.predict(test["text"].tolist()).tolist()),
            accuracy(asr["label"], pipe.predict(asr["text"].tolist()).tolist()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, type=Path, help="da_examples-like table (Parquet or CSV)")
    ap.add_argument("--epochs", type=int, help="override DATrainConfig.epochs")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--baseline-rev", default=BASELINE_REV,
                    help=f"git revision whose train_da is timed beside ours (default {BASELINE_REV}; none: skip)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0], help="seeds of the speed comparison (default 0)")
    ap.add_argument("--out", type=Path, help="keep the model here (default: a temporary folder)")
    ap.add_argument("--no-ablation", action="store_true", help="skip the run without augmented rows")
    ap.add_argument("--no-normalise", action="store_true", help="train on the texts as they are")
    ap.add_argument("--by-session", action="store_true",
                    help="also train on a by-session split of the non-augmented rows (needs session_id)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    if args.baseline_rev != "none":
        compare(args.data, args.baseline_rev, args.seeds)

    cfg = dataclasses.replace(DATrainConfig(threads=1, seed=args.seed, normalise=not args.no_normalise),
                              **({"epochs": args.epochs} if args.epochs else {}))
    raw_table = read_text_table(args.data)
    table = prepare_table(raw_table, args.data, seed=cfg.seed)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp) / "model"
        start = time.perf_counter()
        result = train_da(table, out, cfg, source=args.data)
        train_s = time.perf_counter() - start
        clf = DAClassifier.load(out, cache_size=0, threads=1)
        test_texts = table.loc[table["split"] == "test", "text"].tolist()
        med, p90 = latency_ms(clf, test_texts)
        rate = throughput(clf, test_texts)
        asr = asr_table(clf.labels)
        robust = robustness(result, asr)
        raw = raw_tfidf(table, asr, cfg.baseline_c)
        plain = None
        if not args.no_ablation and table["augmented"].any():
            plain = train_da(table[~table["augmented"]], Path(tmp) / "no_aug", cfg, source=args.data)
        by_session = None
        if args.by_session:
            originals = raw_table[~raw_table["augmented"].astype(bool)] if "augmented" in raw_table else raw_table
            originals = originals.reset_index(drop=True)
            resplit = split_by_protocol(originals, session_splits(originals["session_id"], seed=cfg.seed),
                                        "session", source=args.data)
            by_session = train_da(prepare_table(resplit, args.data, seed=cfg.seed), Path(tmp) / "by_session",
                                  cfg, source=args.data)
    m = result.metrics
    majority = m["majority_class"]["label"]
    text_kind = "normalised" if m["normalised"] else "raw"
    rows = [
        ("rows (train incl. augmented / val / test)",
         f"{m['n_train']} ({m['n_train_augmented']} aug) / {m['n_val']} / {m['n_test']}", ""),
        ("text fed to the models", text_kind, ""),
        ("train-da wall time, 1 thread",
         f"{train_s:.1f} s ({m['steps']} steps, {m['epochs']} epochs, best step {m['best_step']})",
         "ok" if train_s <= TRAIN_TARGET_S else f"over {TRAIN_TARGET_S:.0f} s"),
        ("test accuracy / macro-F1 (ALBERT tiny)", f"{m['accuracy']:.4f} / {m['macro_f1']:.4f}",
         "ok" if m["accuracy"] >= m["baseline"]["accuracy"] - 0.01 else "over 1 point below TF-IDF"),
        (f"test accuracy / macro-F1 (TF-IDF + LR, {text_kind})",
         f"{m['baseline']['accuracy']:.4f} / {m['baseline']['macro_f1']:.4f}", ""),
        ("test accuracy (TF-IDF + LR, raw text)", f"{raw[0]:.4f}", ""),
        ("majority-class test accuracy", f"{m['majority_class']['accuracy']:.4f}", ""),
        ("latency, 1 utterance (median / p90)", f"{med:.2f} / {p90:.2f} ms",
         "ok" if med < LATENCY_TARGET_MS else f"over {LATENCY_TARGET_MS} ms"),
        ("batch throughput (batches of 64)", f"{rate:,.0f} utt/s", ""),
    ]
    if len(asr):
        rows += [
            (f"ASR-like accuracy on {len(asr)}: ALBERT / TF-IDF",
             f"{robust['albert']:.3f} / {robust['tfidf']:.3f}", ""),
            ("ASR-like accuracy: TF-IDF raw text / majority",
             f"{raw[1]:.3f} / {accuracy(asr['label'], [majority] * len(asr)):.3f} ({majority})", ""),
        ]
    if plain is not None:
        p = plain.metrics
        rows += [
            ("without augmentation: test ALBERT / TF-IDF", f"{p['accuracy']:.4f} / {p['baseline']['accuracy']:.4f}",
             "ok" if p["accuracy"] >= p["baseline"]["accuracy"] - 0.01 else "over 1 point below TF-IDF"),
        ]
        if len(asr):
            r = robustness(plain, asr)
            rows.append(("without augmentation: ASR-like ALBERT / TF-IDF", f"{r['albert']:.3f} / {r['tfidf']:.3f}",
                         ""))
    if by_session is not None:
        b = by_session.metrics
        rows.append(("by-session split, no augmentation: test ALBERT / TF-IDF",
                     f"{b['accuracy']:.4f} / {b['baseline']['accuracy']:.4f}", ""))
    width = max(len(r[0]) for r in rows)
    print(f"DA classifier benchmark on {args.data}")
    for name, value, verdict in rows:
        print(f"  {name:<{width}}  {value:<34} {verdict}")


if __name__ == "__main__":
    main()
