"""How corpus-like are simulated dialogues? Simulated ELD vs held-out corpus dialogues.

Dialogues are simulated in the environment (`BatchedFindTaskEnv`, clean
perception, episode i seeded with seed + i) between a user model and the
corpus-derived HEL (`policies.CorpusExpert`, fit on the replay of the
simulator's training sessions), once with the behaviour-cloned simulator and
once with the hand-written `RuleUser` as a reference. They are compared with
the replay of the held-out sessions the simulator was scored on:

- ELD dialogue-act distributions: unigram (incl. "none" = silence) and bigram
  (previous ELD act -> act within a task, "<s>" at the start), as
  Jensen-Shannon distances (base 2, so in [0, 1]);
- dialogue length (turns = HEL actions per task): means and the JS distance of
  the histograms over 0..M turns plus one bin for corpus tasks longer than the
  environment's limit M;
- success rate (corpus: the task's annotated success; environment: the goal
  object handed over within M turns).

Output folder (temporary folder renamed into place): `fidelity.json` and
`fidelity.png` (DA unigram bars and length histograms, corpus vs simulated).

CLI: `corpus-tools fidelity --tables DIR --simulator MODEL_DIR --out DIR [--episodes N] [--seed S]`.
"""

from __future__ import annotations

import argparse
import io
import json
import logging
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.spatial.distance import jensenshannon
from tqdm import tqdm

from corpus_tools.core.config import Inventory
from corpus_tools.core.errors import InputError
from corpus_tools.core.tables import (
    atomic_write_bytes,
    atomic_write_text,
    check_output_dir,
    staged_dir,
)
from corpus_tools.dialogue.features import ObservationLayout
from corpus_tools.dialogue.replay import replay_corpus
from corpus_tools.env.find_task import BatchedFindTaskEnv, EnvConfig
from corpus_tools.policy.policies import CorpusExpert, Policy
from corpus_tools.simulator.bc_user import BCUser, load_heldout_sessions, read_tables
from corpus_tools.simulator.usermodel import RuleUser, UserPolicy

log = logging.getLogger(__name__)

STAGE = "fidelity"
START = "<s>"


# --------------------------------------------------------------------------- dialogue statistics

def da_labels(inventory: Inventory) -> tuple[str, ...]:
    """ELD act labels: the DA tags, then "none" (silence); index = the replay's y_da code."""
    return tuple(inventory.da_tags) + ("none",)


def dialogue_stats(dialogues: list[list[int]], lengths: list[int], successes: list[bool],
                   labels: tuple[str, ...], max_turns: int) -> dict[str, Any]:
    """DA unigram / bigram counts, length histogram (0..max_turns, then "> max_turns") and success."""
    uni = Counter(labels[d] for dia in dialogues for d in dia)
    bi = Counter(f"{a}->{b}" for dia in dialogues
                 for a, b in zip([START] + [labels[d] for d in dia[:-1]], [labels[d] for d in dia]))
    hist = np.bincount(np.minimum(np.asarray(lengths, np.int64), max_turns + 1), minlength=max_turns + 2)
    return {"n_dialogues": len(dialogues), "n_acts": int(sum(uni.values())),
            "da_unigram": {lab: int(uni.get(lab, 0)) for lab in labels}, "da_bigram": dict(sorted(bi.items())),
            "length_mean": float(np.mean(lengths)) if lengths else float("nan"),
            "length_histogram": hist.tolist(), "success_rate": float(np.mean(successes)) if successes else 0.0}


def js_distance(p: dict[str, int] | list[int], q: dict[str, int] | list[int]) -> float:
    """Jensen-Shannon distance (base 2) of two count tables over the union of their keys."""
    if isinstance(p, dict):
        keys = sorted(set(p) | set(q))
        p, q = [p.get(k, 0) for k in keys], [q.get(k, 0) for k in keys]
    a, b = np.asarray(p, float), np.asarray(q, float)
    if a.sum() == 0 or b.sum() == 0:
        raise ValueError("an empty distribution has no Jensen-Shannon distance")
    return float(jensenshannon(a, b, base=2))


def compare(corpus: dict[str, Any], sim: dict[str, Any]) -> dict[str, float]:
    return {"js_da_unigram": js_distance(corpus["da_unigram"], sim["da_unigram"]),
            "js_da_bigram": js_distance(corpus["da_bigram"], sim["da_bigram"]),
            "js_length": js_distance(corpus["length_histogram"], sim["length_histogram"]),
            "length_mean_diff": sim["length_mean"] - corpus["length_mean"],
            "success_rate_diff": sim["success_rate"] - corpus["success_rate"]}


def corpus_dialogues(rows: pd.DataFrame, tasks: pd.DataFrame) -> tuple[list[list[int]], list[int], list[bool]]:
    """Per replayed task: ELD act codes in turn order, turns (HEL actions), annotated success."""
    success = {(str(s), int(t)): bool(v) for s, t, v in tasks[["session_id", "task_id", "success"]].itertuples(
        index=False)}
    dialogues, lengths, ok = [], [], []
    for (sid, tid), g in rows.sort_values(["session_id", "task_id", "turn"]).groupby(["session_id", "task_id"],
                                                                                     sort=True):
        dialogues.append(g["y_da"].astype(int).tolist())
        lengths.append(int((g["hel_action"] >= 0).sum()))
        ok.append(success[(str(sid), int(tid))])
    return dialogues, lengths, ok


def simulate(user: UserPolicy, policy: Policy, episodes: int, seed: int, inventory: Inventory,
             config: EnvConfig) -> tuple[list[list[int]], list[int], list[bool]]:
    """`episodes` dialogues of `user` with `policy` (slot i seeded seed + i): ELD act codes
    (n_da = silence), turns and success per dialogue."""
    env = BatchedFindTaskEnv(episodes, config, inventory, user=user, autoreset=False)
    n_da = len(inventory.da_tags)
    obs, info = env.reset(seed=seed)
    acts = [[] for _ in range(episodes)]
    turns = np.zeros(episodes, np.int64)
    success = np.zeros(episodes, bool)

    def note(rows: np.ndarray, da: np.ndarray) -> None:
        for i, d in zip(rows.tolist(), da[rows].tolist()):
            acts[i].append(d if d >= 0 else n_da)

    note(np.arange(episodes), info["clean"].da)
    rng = np.random.default_rng(seed)
    while env.active.any():
        active = env.active.copy()
        obs, _, term, _, info = env.step(policy.act(obs, info["action_mask"], rng))
        turns += active
        success |= term
        note(np.flatnonzero(active & ~term), info["clean"].da)
    return acts, turns.tolist(), success.tolist()


# --------------------------------------------------------------------------- plot

def plot(corpus: dict[str, Any], sims: dict[str, dict[str, Any]], labels: tuple[str, ...], path: Path,
         max_turns: int) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 4.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax_da, ax_len = fig.subplots(1, 2, width_ratios=(3, 2))
    series = {"corpus (held-out)": corpus, **{f"simulated: {k}": v for k, v in sims.items()}}
    x = np.arange(len(labels))
    width = 0.8 / len(series)
    for i, (name, stats) in enumerate(series.items()):
        counts = np.array([stats["da_unigram"][lab] for lab in labels], float)
        ax_da.bar(x + (i - (len(series) - 1) / 2) * width, counts / counts.sum(), width, label=name)
    ax_da.set_xticks(x, labels, rotation=45, ha="right")
    ax_da.set_ylabel("share of ELD acts")
    ax_da.set_title("ELD dialogue acts")
    ax_da.legend(fontsize=8)
    bins = np.arange(max_turns + 2)
    for name, stats in series.items():
        h = np.asarray(stats["length_histogram"], float)
        ax_len.step(bins, h / h.sum(), where="mid", label=f"{name} (mean {stats['length_mean']:.1f})")
    ticks = [*range(0, max_turns, 2), max_turns + 1]
    ax_len.set_xticks(ticks, [str(b) if b <= max_turns else f">{max_turns}" for b in ticks])
    ax_len.set_xlabel("turns per task (HEL actions)")
    ax_len.set_ylabel("share of tasks")
    ax_len.set_title("dialogue length")
    ax_len.legend(fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    atomic_write_bytes(buf.getvalue(), path)


# --------------------------------------------------------------------------- the stage


def fidelity(moves: pd.DataFrame, tasks: pd.DataFrame, simulator_dir: str | Path, out: str | Path,
             episodes: int = 1000, seed: int = 0, config: EnvConfig | None = None,
             progress: bool = False) -> dict[str, Any]:
    """Compare simulated with held-out corpus dialogues; writes fidelity.json / .png into `out`."""
    out = check_output_dir(out, STAGE)
    if episodes < 1:
        raise InputError("--episodes", f"must be >= 1, got {episodes}")
    config = config or EnvConfig()
    bc = BCUser.load(simulator_dir)
    inv = bc.inventory
    heldout = set(load_heldout_sessions(simulator_dir))
    rows = replay_corpus(moves, tasks, inv)
    sid = rows["session_id"].astype(str)
    test_rows, train_rows = rows[sid.isin(heldout)], rows[~sid.isin(heldout)]
    if test_rows.empty or train_rows[train_rows["hel_action"] >= 0].empty:
        raise InputError(simulator_dir, "the tables hold none of the simulator's held-out (or training) sessions")
    labels = da_labels(inv)
    m = config.turn_limit
    corpus = dialogue_stats(*corpus_dialogues(test_rows, tasks), labels, m)
    expert = CorpusExpert.fit(train_rows, ObservationLayout(inv))
    sims: dict[str, dict[str, Any]] = {}
    users = {"bc": bc, "rule": RuleUser(inv)}
    for name, user in tqdm(users.items(), desc="fidelity", unit="user model", disable=not progress):
        stats = dialogue_stats(*simulate(user, expert, episodes, seed, inv, config), labels, m)
        sims[name] = {**stats, **compare(corpus, stats)}
    result = {"simulator": str(simulator_dir), "episodes": episodes, "seed": seed, "max_turns": m,
              "hel_policy": "CorpusExpert fit on the simulator's training sessions",
              "heldout_sessions": sorted(heldout), "labels": list(labels), "corpus": corpus, "simulated": sims}
    with staged_dir(out, STAGE) as tmp:
        atomic_write_text(json.dumps(result, indent=1) + "\n", tmp / "fidelity.json")
        plot(corpus, sims, labels, tmp / "fidelity.png", m)
    return result


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--tables", required=True, type=Path, help="folder with moves.parquet and tasks.parquet")
    parser.add_argument("--simulator", required=True, type=Path, help="folder written by fit-simulator")
    parser.add_argument("--out", required=True, type=Path, help="output folder (fidelity.json, fidelity.png)")
    parser.add_argument("--episodes", type=int, default=1000, help="simulated dialogues per user model")
    parser.add_argument("--seed", type=int, default=0, help="episode i is seeded seed + i")


def run(args: argparse.Namespace) -> int:
    check_output_dir(args.out, STAGE)
    moves, tasks = read_tables(args.tables)
    res = fidelity(moves, tasks, args.simulator, args.out, args.episodes, args.seed, progress=True)
    c, bc, rule = res["corpus"], res["simulated"]["bc"], res["simulated"]["rule"]
    log.info("fidelity: %d held-out tasks vs %d simulated dialogues each; JS DA unigram bc %.3f / rule %.3f, "
             "bigram bc %.3f / rule %.3f, length bc %.3f / rule %.3f; mean turns corpus %.2f, bc %.2f, rule %.2f; "
             "success corpus %.3f, bc %.3f, rule %.3f -> %s", c["n_dialogues"], res["episodes"],
             bc["js_da_unigram"], rule["js_da_unigram"], bc["js_da_bigram"], rule["js_da_bigram"],
             bc["js_length"], rule["js_length"], c["length_mean"], bc["length_mean"], rule["length_mean"],
             c["success_rate"], bc["success_rate"], rule["success_rate"], args.out)
    return 0
