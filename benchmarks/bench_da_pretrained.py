"""A pretrained backbone against the TF-IDF baseline on the pipeline's augmented DA training table.

    python benchmarks/bench_da_pretrained.py --data data/processed/paper/da_train.parquet \
        [--backbone minilm] [--max-steps 240] [--lr 5e-5] [--threads 2] [--ood TABLES] [--out results.json]

Reads the table `corpus-tools augment` writes (its split column: by session under the default
`split` protocol), orders each session's rows as parsed (an augmented copy takes the place of the
row it copies, `source_row`), and trains `train-da`'s context-aware classifier (previous turn as
the second segment, `--speaker-col speaker`) with the given backbone and step budget. Reports test
accuracy, macro-F1, the TF-IDF + LR baseline on the same split, the calibration (temperature, test
ECE before and after) and the wall time; with --ood (a folder written by `corpus-tools parse`,
e.g. of `synth --preset ood --seed 777`) also both models' accuracy on its utterances. Run it with
`OMP_NUM_THREADS=2 OMP_WAIT_POLICY=PASSIVE` for two threads on a shared machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from corpus_tools.perception.classifier import read_text_table
from corpus_tools.perception.train_da import DATrainConfig, prepare_table, train_da

#: Context columns of the augmented table once `ordered` added the turn column.
CONTEXT = {"dialogue_col": "session_id", "order_col": "turn", "speaker_col": "speaker", "label_col": None}
#: The same context read from a parsed corpus's moves table (turns ordered by start time).
OOD_CONTEXT = {"dialogue_col": "session_id", "order_col": "start_s", "speaker_col": "speaker", "label_col": None}


def ordered(table: pd.DataFrame) -> pd.DataFrame:
    """The augmented table with a `turn` column: a parsed row's position, a copy's source row's."""
    turn = table.index.to_series().where(~table["augmented"].astype(bool), table["source_row"])
    return table.assign(turn=turn.astype("int64").to_numpy())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", required=True, type=Path, help="da_train.parquet written by corpus-tools augment")
    parser.add_argument("--backbone", default="minilm", help="train-da backbone (default: %(default)s)")
    parser.add_argument("--max-steps", type=int, default=240, help="step budget (default: %(default)s)")
    parser.add_argument("--lr", type=float, default=5e-5, help="learning rate (default: %(default)s)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="training seed (default: %(default)s)")
    parser.add_argument("--ood", type=Path, default=None, help="a parsed out-of-distribution corpus to score on")
    parser.add_argument("--out", type=Path, default=None, help="write the results as JSON here")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    cfg = dataclasses.replace(DATrainConfig(), backbone=args.backbone, max_steps=args.max_steps, lr=args.lr,
                              threads=args.threads, seed=args.seed, eval_every=max(1, args.max_steps // 2))
    table = prepare_table(ordered(read_text_table(args.data)), args.data, seed=cfg.seed, context=CONTEXT)
    with tempfile.TemporaryDirectory() as tmp:
        run = train_da(table, Path(tmp) / "da", cfg, source=args.data, context=CONTEXT)
    m, cal = run.metrics, run.metrics["calibration"]
    results = {"backbone": args.backbone, "steps": m["steps"], "best_step": m["best_step"], "lr": args.lr,
               "threads": args.threads, "n_train": m["n_train"], "n_val": m["n_val"], "n_test": m["n_test"],
               "test_accuracy": m["accuracy"], "test_macro_f1": m["macro_f1"], "val_accuracy": m["val"]["accuracy"],
               "tfidf_lr_test_accuracy": m["baseline"]["accuracy"], "temperature": cal["temperature"],
               "test_ece_before": cal["test_ece_before"], "test_ece_after": cal["test_ece_after"],
               "wall_time_s": m["wall_time_s"]}
    if args.ood is not None:
        moves = pd.read_parquet(args.ood / "moves.parquet")
        moves = moves[moves["text"].notna() & moves["da"].notna()].reset_index(drop=True)
        ood = prepare_table(moves, args.ood, label_col="da", context=OOD_CONTEXT)
        pred = run.classifier.predict(ood["text"].tolist(), ood["context"].tolist())
        norm = run.normaliser
        tfidf = run.baseline.predict([norm(t) if norm else t for t in ood["text"]])
        results.update(n_ood=len(ood), ood_accuracy=float(np.mean(np.asarray(pred) == ood["label"].to_numpy())),
                       tfidf_lr_ood_accuracy=float(np.mean(tfidf == ood["label"].to_numpy())))
    if args.out is not None:
        args.out.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
