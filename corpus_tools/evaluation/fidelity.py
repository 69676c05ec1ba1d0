"""How corpus-like are simulated dialogues? Simulated ELD vs held-out corpus dialogues.

The behaviour-cloned simulator (and the hand-written `RuleUser` as a reference) plays against the
corpus-derived HEL in the environment; ELD's dialogue-act unigrams and bigrams, dialogue lengths
and success are compared with the held-out sessions (Jensen-Shannon distances). Writes
`fidelity.json` and `fidelity.png`; details: docs/ARCHITECTURE.md, "fidelity".
"""

from __future__ import annotations

import argparse
import json
import logging
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.spatial.distance import jensenshannon

from corpus_tools.core.progress import progress_bar
from corpus_tools.core.config import Inventory, load_settings
from corpus_tools.core.errors import InputError
from corpus_tools.core.plotting import new_figure, save_png
from corpus_tools.core.spec import ACTION_ID, ACTION_NAMES, N_ACTIONS, Intent, IntentCodes
from corpus_tools.core.tables import (
    atomic_write_text,
    check_output_dir,
    read_tables,
    staged_dir,
)
from corpus_tools.corpus.split import load_or_make_split, session_splits, sessions_of
from corpus_tools.dialogue.eld_text import template_utterance
from corpus_tools.dialogue.features import ANSWER_DAS, FeatureLayout, ObservationLayout
from corpus_tools.dialogue.replay import replay_corpus
from corpus_tools.env.find_task import BatchedFindTaskEnv, EnvConfig
from corpus_tools.env.rollout import EpisodeTally, Observer, Step, rollout
from corpus_tools.evaluation.settings import FidelityConfig
from corpus_tools.perception.utterances import UtterancePool, says_its_slots
from corpus_tools.policy.policies import CorpusExpert, Policy, group_actor
from corpus_tools.simulator.bc_user import BCUser
from corpus_tools.simulator.usermodel import RuleUser, UserPolicy

log = logging.getLogger(__name__)

STAGE = "fidelity"
#: HEL acts that ask for nothing (after them an answer, `features.ANSWER_DAS`, answers nothing).
NOT_ASKING = ("acknowledge", "put_back")
#: ELD H-O acts that need an object in ELD's hand (ELD never holds one in the task).
NEEDS_OBJECT = ("show", "hand-over", "put-back")
COHERENCE_KINDS = ("answer_without_question", "opening_answer", "physical_needs_object", "physical_nothing_open")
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


def coherence(hel_last: np.ndarray, da: np.ndarray, ho: np.ndarray, opened: np.ndarray | None,
              inventory: Inventory) -> dict[str, float]:
    """Violations per 1,000 ELD acts by kind (`COHERENCE_KINDS`): an answer (reply-y / -n / -w)
    after a HEL act that asked nothing, an answer as the opening act, an H-O act that needs an
    object in ELD's hand, a take-out while no location is open (`opened` None: not known, NaN).
    Codes: hel_last = action id (N_ACTIONS = none), da = DA tag index (-1 or n_da = silence),
    ho = H-O index (-1 = none)."""
    tags, hos = inventory.da_tags, inventory.ho_actions
    answer = np.isin(da, [tags.index(t) for t in ANSWER_DAS if t in tags])
    opening = hel_last == N_ACTIONS
    quiet = np.isin(hel_last, [ACTION_ID[a] for a in NOT_ASKING]) | opening
    needs = np.isin(ho, [hos.index(h) for h in NEEDS_OBJECT if h in hos])
    n = max(len(da), 1)
    out = {"answer_without_question": 1000 * float((answer & quiet).sum()) / n,
           "opening_answer": 1000 * float((answer & opening).sum()) / n,
           "physical_needs_object": 1000 * float(needs.sum()) / n, "physical_nothing_open": float("nan")}
    if opened is not None and "take-out" in hos:
        out["physical_nothing_open"] = 1000 * float(((ho == hos.index("take-out")) & ~opened).sum()) / n
    return out


def corpus_coherence(rows: pd.DataFrame, layout: FeatureLayout, inventory: Inventory) -> dict[str, float]:
    """`coherence` of the replayed corpus turns (whether a location is open is not replayed)."""
    feats = np.stack(rows["features"].to_numpy()) if len(rows) else np.zeros((0, layout.size))
    da = rows["y_da"].to_numpy(np.int64)
    return coherence(feats[:, layout.slices["hel_last"]].argmax(1), np.where(da < len(inventory.da_tags), da, -1),
                     rows["y_ho"].to_numpy(np.int64) - 1, None, inventory)


def words_intent_mismatch(pool: UtterancePool, intents: list[Intent], seed: int) -> dict[str, float]:
    """Per 1,000 ELD acts with words: how often the corpus words `pool` realises an intent with
    (`UtterancePool.realise_text`, seeded) do not say every slot the intent carries
    (`says_its_slots`): the pool has no utterance of the intent's DA saying that much, so it
    backs off to one that says less. `fallback`: no utterance of the DA at all (bare slot words)."""
    rng = np.random.default_rng(seed)
    before, bad = pool.n_fallbacks, 0
    for intent in intents:
        bad += not says_its_slots(pool.realise_text(intent, rng), intent, pool.inventory)
    n = max(len(intents), 1)
    return {"words_intent_mismatch": 1000 * bad / n, "fallback": 1000 * (pool.n_fallbacks - before) / n,
            "acts": len(intents)}


@dataclass
class Simulated:
    """What `simulate` returns: ELD act codes per dialogue, turns, success, coherence, ELD's spoken
    clean intents (in order) and transcripts."""

    dialogues: list[list[int]]
    lengths: list[int]
    successes: list[bool]
    coherence: dict[str, float]
    spoken: list[Intent]
    transcripts: list[list[str]]


class _Notes(Observer):
    """What `simulate` keeps of each step: ELD's act codes per dialogue, the codes `coherence`
    reads, and the first dialogues as text."""

    def __init__(self, env: BatchedFindTaskEnv, n_transcripts: int) -> None:
        self.env, self.n_da = env, len(env.inventory.da_tags)
        self.acts: list[list[int]] = [[] for _ in range(env.n)]
        self.transcripts: list[list[str]] = [[] for _ in range(min(n_transcripts, env.n))]
        self.seen: dict[str, list[np.ndarray]] = {"hel": [], "da": [], "ho": [], "opened": []}
        self.spoken: list[Intent] = []
        self.tally = EpisodeTally(env.n)

    def note(self, rows: np.ndarray, clean: IntentCodes) -> None:
        """ELD's acts `clean` of `rows` (what the env's slots hold now)."""
        env, inventory = self.env, self.env.inventory
        for i, d in zip(rows.tolist(), clean.da[rows].tolist()):
            self.acts[i].append(d if d >= 0 else self.n_da)
        for key, value in (("hel", env.last_hel[rows]), ("da", clean.da[rows]), ("ho", clean.ho[rows]),
                           ("opened", env.opened[rows].any(1))):
            self.seen[key].append(value.copy())
        for i in rows[clean.da[rows] >= 0].tolist():
            self.spoken.append(env.codec.decode(tuple(int(c[i]) for c in clean)))
        for i in rows[rows < len(self.transcripts)].tolist():
            intent = env.codec.decode(tuple(int(c[i]) for c in clean))
            self.transcripts[i].append(f"ELD: {template_utterance(intent, inventory) or '(silence)'}"
                                       + (f"  [points at {intent.point_target}]" if intent.point_target else "")
                                       + (f"  [{intent.ho_action}]" if intent.ho_action else ""))

    def on_reset(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        self.note(np.arange(self.env.n), info["clean"])

    def on_step(self, step: Step) -> None:
        for i in step.rows[step.rows < len(self.transcripts)].tolist():
            self.transcripts[i].append(f"HEL: {ACTION_NAMES[int(step.actions[i])]}")
        self.tally.on_step(step)
        self.note(step.rows[~step.terminated[step.rows]], step.next_info["clean"])


def simulate(user: UserPolicy, policy: Policy, episodes: int, seed: int, inventory: Inventory,
             config: EnvConfig, n_transcripts: int = 3) -> Simulated:
    """`episodes` dialogues of `user` with `policy` (slot i seeded seed + i): ELD act codes
    (n_da = silence), turns and success per dialogue, the coherence of ELD's acts and the
    first `n_transcripts` dialogues as text (ELD's words from `record.template_utterance`)."""
    env = BatchedFindTaskEnv(episodes, config, inventory, user=user, autoreset=False)
    notes = _Notes(env, n_transcripts)
    actor = group_actor([policy], [np.random.default_rng(seed)], [0, episodes], whole_groups=True)
    rollout(env, actor, [notes], seed=seed)
    transcripts, success = notes.transcripts, notes.tally.success
    for i, ok in enumerate(success[:len(transcripts)].tolist()):
        transcripts[i].append("(success)" if ok else "(no success)")
    cat = {k: np.concatenate(v) for k, v in notes.seen.items()}
    return Simulated(notes.acts, notes.tally.turns.tolist(), success.tolist(),
                     coherence(cat["hel"], cat["da"], cat["ho"], cat["opened"], inventory), notes.spoken,
                     transcripts)


# --------------------------------------------------------------------------- plot

def plot(corpus: dict[str, Any], sims: dict[str, dict[str, Any]], labels: tuple[str, ...], path: Path,
         max_turns: int) -> None:
    fig = new_figure(12, 4.5)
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
    save_png(fig, path)


# --------------------------------------------------------------------------- the stage


def fidelity(moves: pd.DataFrame, tasks: pd.DataFrame, simulator_dir: str | Path, out: str | Path,
             episodes: int = 1000, seed: int = 0, config: EnvConfig | None = None,
             progress: bool = False, splits: pd.DataFrame | None = None) -> dict[str, Any]:
    """Compare simulated with held-out corpus dialogues; writes fidelity.json / .png and
    dialogues.txt into `out`.

    The held-out dialogues are the test sessions of the corpus's session split (`splits`,
    default `corpus.split.session_splits`); the corpus expert playing HEL is fit on the others."""
    out = check_output_dir(out, STAGE)
    if episodes < 1:
        raise InputError("--episodes", f"must be >= 1, got {episodes}")
    config = config or EnvConfig()
    bc = BCUser.load(simulator_dir)
    inv = bc.inventory
    if splits is None:
        splits = session_splits(moves["session_id"].astype(str).unique().tolist(), source=simulator_dir)
    heldout = sessions_of(splits, "test")
    rows = replay_corpus(moves, tasks, inv)
    sid = rows["session_id"].astype(str)
    test_rows, train_rows = rows[sid.isin(heldout)], rows[~sid.isin(heldout)]
    if test_rows.empty or train_rows[train_rows["hel_action"] >= 0].empty:
        raise InputError(simulator_dir, "the tables hold none of the split's held-out (or training) sessions")
    labels = da_labels(inv)
    m = config.turn_limit
    corpus = dialogue_stats(*corpus_dialogues(test_rows, tasks), labels, m)
    corpus["coherence"] = corpus_coherence(test_rows, FeatureLayout(inv), inv)
    try:  # the held-out sessions' ELD words; a corpus without words has no mismatch to measure
        pool: UtterancePool | None = UtterancePool.from_moves(moves, inv, sessions=heldout)
    except InputError as exc:
        log.warning("fidelity: no words-intent mismatch measured (%s)", exc)
        pool = None
    corpus["words"] = None if pool is None else {
        "words_intent_mismatch": 1000 * pool.n_dropped / (len(pool) + pool.n_dropped), "fallback": 0.0,
        "acts": len(pool) + pool.n_dropped}
    expert = CorpusExpert.fit(train_rows, ObservationLayout(inv))
    sims: dict[str, dict[str, Any]] = {}
    texts: list[str] = []
    users = {"bc": bc, "rule": RuleUser(inv)}
    for name, user in progress_bar(users.items(), desc="fidelity", unit="user model", enabled=progress):
        sim = simulate(user, expert, episodes, seed, inv, config)
        stats = dialogue_stats(sim.dialogues, sim.lengths, sim.successes, labels, m)
        sims[name] = {**stats, **compare(corpus, stats), "coherence": sim.coherence,
                      "words": None if pool is None else words_intent_mismatch(pool, sim.spoken, seed)}
        texts += [f"== simulated user {name!r}, dialogue {i} (HEL: the corpus expert) ==\n" + "\n".join(t)
                  for i, t in enumerate(sim.transcripts)]
    result = {"simulator": str(simulator_dir), "episodes": episodes, "seed": seed, "max_turns": m,
              "hel_policy": "CorpusExpert fit on the split's train and val sessions",
              "heldout_sessions": sorted(heldout), "labels": list(labels), "corpus": corpus, "simulated": sims,
              "coherence_kinds": list(COHERENCE_KINDS)}
    with staged_dir(out, STAGE) as tmp:
        atomic_write_text(json.dumps(result, indent=1) + "\n", tmp / "fidelity.json")
        plot(corpus, sims, labels, tmp / "fidelity.png", m)
        atomic_write_text("\n\n".join(texts) + "\n", tmp / "dialogues.txt")
    return result


def run(args: argparse.Namespace) -> int:
    check_output_dir(args.out, STAGE)
    cfg = load_settings(FidelityConfig, args)
    moves, tasks = read_tables(args.tables)
    splits = load_or_make_split(args.splits, moves["session_id"].astype(str).unique().tolist(), args.tables)
    res = fidelity(moves, tasks, args.simulator, args.out, cfg.episodes, cfg.seed, progress=True, splits=splits)
    c, bc, rule = res["corpus"], res["simulated"]["bc"], res["simulated"]["rule"]
    log.info("fidelity: %d held-out tasks vs %d simulated dialogues each; JS DA unigram bc %.3f / rule %.3f, "
             "bigram bc %.3f / rule %.3f, length bc %.3f / rule %.3f; mean turns corpus %.2f, bc %.2f, rule %.2f; "
             "success corpus %.3f, bc %.3f, rule %.3f -> %s", c["n_dialogues"], res["episodes"],
             bc["js_da_unigram"], rule["js_da_unigram"], bc["js_da_bigram"], rule["js_da_bigram"],
             bc["js_length"], rule["js_length"], c["length_mean"], bc["length_mean"], rule["length_mean"],
             c["success_rate"], bc["success_rate"], rule["success_rate"], args.out)
    if c["words"] is not None:
        log.info("fidelity: words that do not say the intent's slots per 1,000 ELD acts: corpus %.1f, bc %.1f, "
                 "rule %.1f", c["words"]["words_intent_mismatch"], bc["words"]["words_intent_mismatch"],
                 rule["words"]["words_intent_mismatch"])
    return 0
