"""The DA classifier with and without context, on the same by-session split of a parsed corpus.

    python benchmarks/bench_da_context.py --tables data/processed/paper [--ood TABLES] [--epochs N] [--seed N]
        [--set FIELD=VALUE ...] [--out FILE]

Reads `moves.parquet` (utterances with `da`, `session_id`, `start_s`,
`speaker`), makes one 80/10/10 split by session (`train_da.prepare_table`
with context), then trains `train-da`'s tiny ALBERT twice on it: on the
utterance alone (the paper's protocol) and with the previous turn as a second
segment (`--dialogue-col session_id --order-col start_s --speaker-col
speaker`), and a third time with the previous turn's annotated act before its
text (`--context-label`). Reports test accuracy of both, of the utterance-only TF-IDF + LR
baseline, and both models on the hand-written ASR-like utterances of
tests/data/asr_like_utterances.csv (their `previous` column is the context;
the previous speaker is taken to be the other one; for `context_act` the
previous act is the label of the set's row holding the previous text, where
there is one). `--ood` also scores both
models and the baseline on every utterance of another parsed corpus, e.g. the
held-out style (`corpus-tools synth --preset ood --seed 777`), with its own
previous turns as contexts. One torch thread.

Every model is trained with `CONTEXT_SETTINGS` (a 500-piece vocabulary, 15 epochs) on
top of `DATrainConfig`; the context models give the previous turn ALBERT's second
token type (`DATrainConfig.segment_ids`). `--set FIELD=VALUE` overrides any
field, e.g. `--set vocab_size=2000 --set segment_ids=false` for the earlier
settings.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from corpus_tools.core.config import section_from_dict  # noqa: E402
from corpus_tools.perception.classifier import NO_CONTEXT, OTHER_SPEAKER, act_token  # noqa: E402
from corpus_tools.perception.train_da import DATrainConfig, prepare_table, train_da  # noqa: E402

CONTEXT = {"dialogue_col": "session_id", "order_col": "start_s", "speaker_col": "speaker", "label_col": None}
#: the previous turn's annotated act before its text (`train-da --context-label`)
CONTEXT_ACT = {**CONTEXT, "label_col": "da"}
MODELS = {"utterance_only": None, "context": CONTEXT, "context_act": CONTEXT_ACT}
#: DATrainConfig fields every model here is trained with (`--set` overrides them): the
#: context-aware classifier's vocabulary, chosen on a held-out-style development corpus
#: (`synth --preset ood --seed 778`), never on the OOD set scored here, and the 15-epoch
#: budget its figures were measured with (train-da's default is 12).
CONTEXT_SETTINGS = {"vocab_size": "500", "epochs": "15"}
ASR_CSV = REPO / "tests" / "data" / "asr_like_utterances.csv"


def _utterances(tables: Path) -> pd.DataFrame:
    moves = pd.read_parquet(tables / "moves.parquet")
    return moves[moves["text"].notna() & moves["da"].notna()].reset_index(drop=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tables", required=True, type=Path, help="folder written by corpus-tools parse")
    parser.add_argument("--epochs", type=int, default=None, help="train-da epochs (default: CONTEXT_SETTINGS's 15)")
    parser.add_argument("--models", nargs="+", choices=sorted(MODELS), default=list(MODELS),
                        help="which classifiers to train (default: all three)")
    parser.add_argument("--ood", type=Path, default=None, help="a parsed out-of-distribution corpus to score on")
    parser.add_argument("--out", type=Path, default=None, help="write the results as JSON here")
    parser.add_argument("--seed", type=int, default=None, help="split and training seed (default: DATrainConfig's)")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a DATrainConfig field (YAML value), e.g. --set token_dropout=0.1; repeatable")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    moves = _utterances(args.tables)
    cfg = DATrainConfig() if args.seed is None else dataclasses.replace(DATrainConfig(), seed=args.seed)
    overrides = {**CONTEXT_SETTINGS, **({} if args.epochs is None else {"epochs": str(args.epochs)}),
                 **dict(item.split("=", 1) for item in args.set)}
    cfg = section_from_dict(DATrainConfig, {k: yaml.safe_load(v) for k, v in overrides.items()}, "--set", base=cfg)
    tables = {name: prepare_table(moves, args.tables, label_col="da", seed=cfg.seed, context=ctx or CONTEXT)
              for name, ctx in MODELS.items() if name in args.models}
    tables = {name: t.drop(columns=["context"]) if MODELS[name] is None else t for name, t in tables.items()}
    asr = pd.read_csv(ASR_CSV, keep_default_na=False)
    act_of = dict(zip(asr["text"], asr["label"]))
    asr_ctx = {"context": [f"{OTHER_SPEAKER} {p}" if p else NO_CONTEXT for p in asr["previous"]],
               "context_act": [NO_CONTEXT if not p else f"{OTHER_SPEAKER} {act_token(act_of[p])} {p}"
                               if p in act_of else f"{OTHER_SPEAKER} {p}" for p in asr["previous"]]}
    ood = {} if args.ood is None else {
        name: prepare_table(_utterances(args.ood), args.ood, label_col="da", context=ctx or CONTEXT)
        for name, ctx in MODELS.items() if name in args.models}
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, table in tables.items():
            context = MODELS[name]
            run = train_da(table, Path(tmp) / name, cfg, source=args.tables, context=context)
            known = asr["label"].isin(run.classifier.labels).to_numpy()
            pred = run.classifier.predict(asr["text"].tolist(), asr_ctx[name] if context else None)
            results[name] = {"test_accuracy": run.metrics["accuracy"], "test_macro_f1": run.metrics["macro_f1"],
                             "tfidf_lr_test_accuracy": run.metrics["baseline"]["accuracy"],
                             "asr_like_accuracy": float((np.asarray(pred) == asr["label"].to_numpy())[known].mean()),
                             "wall_time_s": run.metrics["wall_time_s"], "epochs": run.metrics["epochs"]}
            norm = run.normaliser
            if ood:
                test = ood[name]
                pred = run.classifier.predict(test["text"].tolist(), test["context"].tolist() if context else None)
                results[name]["ood_accuracy"] = float(np.mean(np.asarray(pred) == test["label"].to_numpy()))
            if context is None:
                if ood:
                    tfidf = run.baseline.predict([norm(t) if norm else t for t in ood[name]["text"]])
                    results["tfidf_lr_ood_accuracy"] = float(np.mean(tfidf == ood[name]["label"].to_numpy()))
                tfidf = run.baseline.predict([norm(t) if norm else t for t in asr["text"]])
                results["tfidf_lr_asr_like_accuracy"] = float((tfidf == asr["label"].to_numpy())[known].mean())
    first = next(iter(tables.values()))
    results.update(n_train=int((first["split"] == "train").sum()), n_test=int((first["split"] == "test").sum()),
                   n_asr_like=len(asr), n_ood=len(next(iter(ood.values()))) if ood else None)
    text = json.dumps(results, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
