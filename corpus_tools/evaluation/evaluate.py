"""Evaluate HEL policies with the columns of the seed's Tables I and II.

Every policy plays the same seeded episodes under each perception condition (clean, user-study
noise, deaf, end to end with --da-model / --extractor / --tables, and the oracle ablation); each
metric pools the runs' episodes (Wilson intervals for rates, t for means). SPEC is a `load_policy` spec
(random | rule | expert:PATH | qnet:PATH); `{seed}` in its path (`dqn_warm=qnet:models/x/dqn_s{seed}/final`)
loads one checkpoint per training seed. Protocol, metrics and outputs: docs/ARCHITECTURE.md, "evaluate".
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from scipy import stats

from corpus_tools.core.progress import progress_bar
from corpus_tools.core.config import (
    Inventory,
    config_hash,
    load_corpus_config,
    load_settings,
)
from corpus_tools.core.errors import InputError
from corpus_tools.core.plotting import new_figure, png_bytes
from corpus_tools.core.spec import ACTION_ID, ACTION_NAMES, IntentCodes
from corpus_tools.core.tables import (
    atomic_write_bytes,
    atomic_write_text,
    check_output_dir,
    staged_dir,
)
from corpus_tools.dialogue.features import ObsCodec, ObservationLayout, ObsFields
from corpus_tools.env.find_task import BatchedFindTaskEnv, EnvConfig, action_masks, deaf
from corpus_tools.env.noise import (
    NOISE_PRESETS,
    NoisyPerception,
    with_noise,
)
from corpus_tools.env.rollout import rollout
from corpus_tools.evaluation.record import record_episodes
from corpus_tools.evaluation.runlog import Reference, RunLog, RunLogger
from corpus_tools.evaluation.settings import EvalConfig
from corpus_tools.evaluation.study import simulate_subjects
from corpus_tools.policy.policies import group_actor
from corpus_tools.simulator.load import load_user
from corpus_tools.simulator.usermodel import UserPolicy

if TYPE_CHECKING:
    from corpus_tools.perception.end_to_end import EndToEndPerception
    from corpus_tools.policy.policies import Policy

log = logging.getLogger(__name__)

STAGE = "evaluate"

#: Perception conditions: name -> (NOISE_PRESETS key, label). "deaf" silences perception;
#: "end-to-end" (only with trained perception given) realises and perceives utterances.
CONDITIONS: dict[str, tuple[str, str]] = {
    "clean": ("none", "clean perception"),
    "user-study": ("user-study", "perception noise at the user-study rates"),
    "deaf": ("none", "deaf: perception returns silence"),
    "oracle": ("user-study", "oracle ablation: user-study noise, the state block compares HEL's hypotheses with "
                             "the hidden goal"),
    "end-to-end": ("none", "end to end: held-out utterances through the trained DA classifier and extractor"),
}
VERIFY_ACTIONS = (ACTION_ID["verify_type"], ACTION_ID["verify_location"])
#: Seeds of evaluation episodes start here (disjoint from training rollouts < 2**31 and
#: from DAgger's checkpoint evaluation at 2**40).
EVAL_SEED_BASE = 2**41
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
SYNTHETIC_NOTE = ("All numbers come from simulated dialogues (a user simulator and synthetic perception "
                  "noise at the seed's user-study rates); they are synthetic, not the seed paper's "
                  "user-study results.")


#: How a metric's interval is made: a rate (a share in [0, 1]) gets the Wilson interval, a mean the
#: t-interval over the episodes, a count per dialogue (never negative) the percentile bootstrap.
KINDS = ("rate", "mean", "count")


@dataclass(frozen=True)
class Metric:
    """A reported column: its key in the run summaries, its table label, its kind (`KINDS`; rates
    are shown as percentages) and which of the report's two tables per condition shows it."""

    key: str
    label: str
    kind: str
    table: str = "dialogue"

    @property
    def percent(self) -> bool:
        return self.kind == "rate"


def _responses(*metrics: tuple[str, str]) -> tuple[Metric, ...]:
    return tuple(Metric(key, label, "rate", "responses") for key, label in metrics)


#: Columns: the seed's Tables I and II and ours, by table.
METRICS: tuple[Metric, ...] = (
    Metric("turns", "Avg. #Turns", "mean"), Metric("moves", "Avg. #Moves", "mean"),
    Metric("success", "Success Rate", "rate"), Metric("wrong_handovers", "Wrong Hand-overs / Dialogue", "count"),
    Metric("first_handover_precision", "First Hand-over Precision", "rate"), Metric("repair_rate", "Repairs", "rate"),
    Metric("illegal_rate", "Illegal Actions", "rate"), Metric("reward", "Avg. Reward", "mean"),
    *_responses(("system_accuracy", "System Acc."), ("im_accuracy", "IM Acc."),
                ("im_share_non_eligible", "IM Contribution to Non-elig. Responses"),
                ("agreement", "Expert Agreement"), ("scored_share", "Scored Responses"),
                ("full_key_share", "Full-key Evidence"), ("verify_rate", "Verifications"),
                ("verify_rate_low_confidence", "Verifications at Confidence < 0.5"),
                ("verify_rate_high_confidence", "Verifications at Confidence >= 0.9"),
                ("perceived_correctly", "Inputs Perceived Correctly"), ("da_error_rate", "DA Errors (measured)"),
                ("slot_error_rate", "Slot Errors (measured)"), ("ssre_rate", "SSREs"), ("wrong_da_rate", "Wrong DAs"),
                ("wrong_point_rate", "Wrong Pointing")),
)
TABLES = {"dialogue": "Dialogues", "responses": "HEL responses and perception"}


def episode_seeds(eval_seed: int, run: int, episodes: int) -> list[int]:
    """Reset seeds of the episodes of run `run` (the same for every policy and condition)."""
    base = EVAL_SEED_BASE + eval_seed * 2**32 + run * episodes
    return list(range(base, base + episodes))


# --------------------------------------------------------------------------- one run

def _ratio(num: float, den: float) -> float:
    return float(num / den) if den else float("nan")


#: What `run_counts` gives per metric: a rate's (count, units) or a mean's per-episode values.
Counts = dict[str, tuple[int, int] | np.ndarray]


def run_counts(run: RunLog) -> Counts:
    """The metrics of one run before dividing (docs/ARCHITECTURE.md, "evaluate"): each rate as
    (count, units), each mean as its per-episode values; responses without held-out evidence
    count for the coverage only."""
    eligible, ok, scored = run.eligible & run.scored, run.perceived_ok, run.scored
    non_eligible = scored & ~eligible
    n, wrong = len(run.actions), run.wrong_handovers
    confidence = run.confidence if len(run.confidence) == n else np.full(n, -1)  # (-1: none recorded)
    tally = run.tally

    def share(flags: np.ndarray, units: np.ndarray | int) -> tuple[int, int]:
        return int(np.sum(flags)), int(np.sum(units)) if isinstance(units, np.ndarray) else int(units)

    return {"turns": run.turns.astype(np.float64), "moves": 2.0 * run.turns, "success": share(run.success, len(run.success)),
            "wrong_handovers": wrong.astype(np.float64),
            "first_handover_precision": share(run.success & (wrong == 0), run.success | (wrong > 0)),
            "repair_rate": (run.repairs[1], run.repairs[0]), "illegal_rate": share(run.illegal, n),
            "reward": np.asarray(run.reward, np.float64),
            "system_accuracy": share(eligible, scored), "im_accuracy": share(eligible & ok, scored & ok),
            "im_share_non_eligible": share(non_eligible & ok, non_eligible), "agreement": share(run.agree, n),
            "scored_share": share(scored, n), "full_key_share": share(run.full_key & scored, scored),
            "verify_rate": share(np.isin(run.actions, VERIFY_ACTIONS), n),
            "verify_rate_low_confidence": share(np.isin(run.actions, VERIFY_ACTIONS) & (confidence == 0),
                                                confidence == 0),
            "verify_rate_high_confidence": share(np.isin(run.actions, VERIFY_ACTIONS) & (confidence == 3),
                                                 confidence == 3),
            "perceived_correctly": share(ok, n),
            "da_error_rate": (run.errors["da"], run.errors["speech"]),
            "slot_error_rate": (run.errors["slots"], run.errors["acts"]),
            "ssre_rate": (tally.ssre, tally.speech), "wrong_da_rate": (tally.wrong_da, tally.speech - tally.ssre),
            "wrong_point_rate": (tally.wrong_point, tally.pointing)}


def summarise(run: RunLog) -> dict[str, float]:
    """The metrics of one run: rates as count / units (NaN without units), means over its episodes."""
    return {k: _ratio(*v) if isinstance(v, tuple) else float(np.mean(v)) for k, v in run_counts(run).items()}


def condition_hook(condition: str, perception: NoisyPerception, end_to_end: EndToEndPerception | None):
    """The environment's perceive hook of a condition (the noise tally counts the acts in all)."""
    if condition == "deaf":
        return lambda clean, rng: deaf(perception.batch(clean, rng), rng)
    if condition == "end-to-end":
        if end_to_end is None:
            raise ValueError("the end-to-end condition needs trained perception")
        return lambda clean, rng: end_to_end.perceive_batch(perception.batch(clean, rng), rng)
    return perception.batch


@dataclass(frozen=True)
class Run:
    """One run to play: a policy, one episode per reset seed, the policy's generator."""

    policy: Policy
    seeds: Sequence[int]
    rng: np.random.Generator


def run_policy(policy: Policy, reference: Reference, seeds: Sequence[int], env_config: EnvConfig,
               inventory: Inventory | None = None, user: UserPolicy | None = None,
               rng: np.random.Generator | None = None, condition: str = "clean",
               end_to_end: EndToEndPerception | None = None) -> RunLog:
    """Play one episode per seed with `policy` (batched, no autoreset) and score every HEL
    response against `reference` on the clean input (`info["clean_state"]` with the clean act).
    Perception follows the condition (noise at `env_config`'s rates, silence, or end to end),
    applied through the environment's perceive hook; the error module is switched off."""
    run = Run(policy, seeds, rng if rng is not None else np.random.default_rng(0))
    return run_policies([run], reference, env_config, inventory, user, condition, end_to_end)[0]


def run_policies(runs: Sequence[Run], reference: Reference, env_config: EnvConfig,
                 inventory: Inventory | None = None, user: UserPolicy | None = None, condition: str = "clean",
                 end_to_end: EndToEndPerception | None = None, observation_keys: bool = True) -> list[RunLog]:
    """`run_policy` of several runs under one condition, stepped together: one batched env whose
    slot groups are the runs (each with its own perception hook, noise generator and tally;
    `BatchedFindTaskEnv` groups), every policy acting on its own run's rows with its own
    generator. Each RunLog is the one playing the run alone gives (its `keys` left empty
    without `observation_keys`); the per-step cost is paid once for all runs instead of once
    per run."""
    inv = inventory or Inventory()
    cfg = dataclasses.replace(env_config, error_rate=0.0, state="oracle" if condition == "oracle" else "belief")
    # also with zero rates, so that the tally counts the acts
    perceptions = [NoisyPerception.from_config(cfg, inv) for _ in runs]
    sizes = [len(r.seeds) for r in runs]
    env = BatchedFindTaskEnv(sum(sizes), dataclasses.replace(cfg, ssre=0.0, wrong_da=0.0, wrong_point=0.0),
                             inv, user, perceive=[condition_hook(condition, p, end_to_end) for p in perceptions],
                             autoreset=False, groups=sizes)
    bounds = np.concatenate([[0], np.cumsum(sizes)]).tolist()
    logger = RunLogger(reference, bounds, env.obs_layout, observation_keys)
    rollout(env, group_actor([r.policy for r in runs], [r.rng for r in runs], bounds), [logger],
            seed=[s for r in runs for s in r.seeds])
    return logger.run_logs([p.tally for p in perceptions])


# --------------------------------------------------------------------------- intervals and the whole evaluation

def mean_ci(values: Sequence[float] | np.ndarray, confidence: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high): the t-interval of the mean over the finite values (NaN ones dropped), for
    unbounded means. One value gives NaN bounds; identical values give a zero-width interval."""
    x = np.asarray([np.nan if v is None else v for v in values], dtype=np.float64)
    x = x[~np.isnan(x)]
    if len(x) == 0:
        return float("nan"), float("nan"), float("nan")
    mean = float(x.mean())
    if len(x) == 1:
        return mean, float("nan"), float("nan")
    sem = float(stats.sem(x))
    if sem == 0.0:
        return mean, mean, mean
    low, high = stats.t.interval(confidence, df=len(x) - 1, loc=mean, scale=sem)
    return mean, float(low), float(high)


def bootstrap_ci(values: np.ndarray, confidence: float = 0.95, resamples: int = 2000) -> tuple[float, float, float]:
    """(mean, low, high): the percentile bootstrap interval of the mean over the episodes (seeded, so
    reproducible; inside the values' range, so never below 0 for counts). One value gives NaN bounds."""
    x = np.asarray(values, np.float64)
    if len(x) < 2:
        return float(x.mean()) if len(x) else float("nan"), float("nan"), float("nan")
    ci = stats.bootstrap((x,), np.mean, n_resamples=resamples, confidence_level=confidence, method="percentile",
                         random_state=np.random.default_rng(0)).confidence_interval
    return float(x.mean()), float(ci.low), float(ci.high)


def wilson_ci(count: int, units: int, confidence: float = 0.95) -> tuple[float, float, float]:
    """(count / units, low, high): the Wilson score interval of a proportion (scipy.stats.binomtest),
    inside [0, 1] also at 0 / n and n / n; NaN without units."""
    if units == 0:
        return float("nan"), float("nan"), float("nan")
    ci = stats.binomtest(count, units).proportion_ci(confidence, method="wilson")
    return count / units, float(ci.low), float(ci.high)


@dataclass(frozen=True)
class PolicyEntry:
    """One evaluated policy: a name and a load_policy spec; `{seed}` in the spec = one model per
    training seed."""

    name: str
    spec: str

    @property
    def per_seed(self) -> bool:
        return "{seed}" in self.spec

    def spec_for(self, seed: int) -> str:
        return self.spec.replace("{seed}", str(seed))


def parse_named(values: Sequence[str], what: str) -> list[tuple[str, str]]:
    """NAME=VALUE pairs; names must be distinct and usable as file names."""
    pairs: list[tuple[str, str]] = []
    for value in values:
        name, sep, rest = value.partition("=")
        if not sep or not rest or not NAME_RE.match(name):
            raise InputError(f"--{what}", f"{value!r} is not NAME=VALUE with a file-name-safe NAME")
        if name in {n for n, _ in pairs}:
            raise InputError(f"--{what}", f"name {name!r} given twice (use {{seed}} in the path for "
                                         "one model per training seed)")
        pairs.append((name, rest))
    return pairs


@dataclass
class Result:
    """One policy under one condition: every run's metrics (`summarise`) and counts (`run_counts`)."""

    policy: str
    condition: str
    runs: list[dict[str, float]] = field(default_factory=list)
    counts: list[Counts] = field(default_factory=list)

    def add(self, run: RunLog) -> None:
        self.runs.append(summarise(run))
        self.counts.append(run_counts(run))

    def interval(self, metric: Metric, confidence: float) -> tuple[float, float, float, int]:
        """(estimate, low, high, units) over the pooled episodes of all runs: a rate's Wilson
        interval of the summed counts, a mean's t-interval or a count's bootstrap over the episodes."""
        if metric.kind == "rate":
            count, units = (sum(c[metric.key][i] for c in self.counts) for i in (0, 1))
            return (*wilson_ci(count, units, confidence), units)
        values = np.concatenate([c[metric.key] for c in self.counts])
        interval = mean_ci if metric.kind == "mean" else bootstrap_ci
        return (*interval(values, confidence), len(values))

    def spread(self, key: str) -> tuple[float, float]:
        """(min, max) of the runs' values (NaN ones dropped): the spread over the training seeds."""
        x = np.asarray([r[key] for r in self.runs], dtype=np.float64)
        x = x[~np.isnan(x)]
        return (float(x.min()), float(x.max())) if len(x) else (float("nan"), float("nan"))


def evaluate_policies(policies: dict[str, list[Policy]], reference: Reference, cfg: EvalConfig,
                      inventory: Inventory | None = None, user: UserPolicy | None = None,
                      progress: bool = False, end_to_end: EndToEndPerception | None = None,
                      ) -> tuple[list[Result], dict[int, int]]:
    """Every policy (one model per run, or the same model for every run) on the same episodes,
    under every condition of CONDITIONS (end to end only with `end_to_end`). Also returns the
    observation keys seen under the user-study noise with their counts (the policy table's rows)."""
    inv = inventory or Inventory()
    n_runs = len(cfg.seeds)
    conditions = [c for c in CONDITIONS if c != "end-to-end" or end_to_end is not None]
    results = {(name, cond): Result(name, cond) for name in policies for cond in conditions}
    seen: dict[int, int] = {}
    for cond in progress_bar(conditions, desc="evaluate", unit="condition", enabled=progress):
        ci = list(CONDITIONS).index(cond)
        jobs = [(name, k) for name in policies for k in range(n_runs)]
        runs = [Run(policies[name][k] if len(policies[name]) == n_runs else policies[name][0],
                    episode_seeds(cfg.eval_seed, k, cfg.episodes), np.random.default_rng([cfg.eval_seed, k, ci]))
                for name, k in jobs]
        logs = run_policies(runs, reference, with_noise(cfg.env, CONDITIONS[cond][0]), inv, user, cond, end_to_end,
                            observation_keys=cond == "user-study")
        for (name, _), run in zip(jobs, logs, strict=True):
            results[(name, cond)].add(run)
            if cond == "user-study":
                for key, count in run.keys.items():
                    seen[key] = seen.get(key, 0) + count
    return list(results.values()), seen


def policy_table(seen: dict[int, int], policies: dict[str, list[Policy]], reference: Reference,
                 cfg: EvalConfig) -> str:
    """Markdown: for the most frequent belief states and perceived acts seen under the user-study
    noise (and every one where a policy verifies), each policy's greedy action (its first model)
    beside the expert's and the held-out eligible set: the paper's interpretability claim made concrete."""
    expert = reference.expert
    codec = expert.codec
    keys = np.array(sorted(seen, key=lambda k: (-seen[k], k)), dtype=np.int64)
    f = codec.all_fields()
    fields = ObsFields(f.state[keys], f.da[keys], f.slots[keys], f.point[keys], f.ho[keys])
    obs = codec.layout.encode_batch(fields.state, _codes_of(fields, codec))
    masks = action_masks(fields.state)
    rng = np.random.default_rng(0)
    shown = {name: np.asarray(models[0].act(obs, masks, rng)) for name, models in policies.items()
             if name != "random"}
    verifies = np.zeros(len(keys), bool)
    for acts in shown.values():
        verifies |= np.isin(acts, VERIFY_ACTIONS)
    rows = sorted(set(range(min(cfg.table_rows, len(keys)))) | set(np.flatnonzero(verifies).tolist()))
    eligible = reference.heldout.eligible_at(keys, reference.min_share)
    scored, _ = reference.heldout.evidence_at(keys)
    names = list(shown)
    lines = ["# Policy table (belief state x perceived act -> action)", "", f"> {SYNTHETIC_NOTE}", "",
             f"The {min(cfg.table_rows, len(keys))} most frequent of the {len(keys)} (belief state, perceived "
             "act) keys the policies met under the user-study noise, and every key where a policy verifies "
             "(verify_type / verify_location). `eligible` = the actions the corpus helpers of the held-out test "
             f"sessions took there with at least {reference.min_share:.0%} of the key's counts (at the first "
             "back-off level with evidence; `unscored` where none has any).", "",
             "| O_T / L / O | perceived act | seen | expert | eligible | " + " | ".join(names) + " |",
             "|---|---|---:|---|---|" + "---|" * len(names)]
    for i in rows:
        rec = codec.describe(int(fields.state_index[i]), int(fields.da[i]),
                             int(fields.slots[i] @ np.array([1, 2, 4])), int(fields.point[i]), int(fields.ho[i]))
        act = " ".join(x for x in (rec["da"], "+".join(rec["slots"]) if rec["slots"] else "",
                                   f"point:{rec['point']}" if rec["point"] != "none" else "",
                                   f"ho:{rec['ho']}" if rec["ho"] != "none" else "") if x)
        cells = [ACTION_NAMES[int(shown[n][i])] + (" ✓" if eligible[i, int(shown[n][i])] else "") for n in names]
        lines.append(f"| {' / '.join(v[0] + v[1:].lower() for v in rec['state'])} | {act} | {seen[int(keys[i])]} | "
                     f"{ACTION_NAMES[int(expert.table[keys[i]])]} | "
                     f"{', '.join(ACTION_NAMES[a] for a in np.flatnonzero(eligible[i])) if scored[i] else 'unscored'} | "
                     + " | ".join(cells) + " |")
    lines += ["", "✓ = eligible. States read Unknown / Match / Mismatch of HEL's belief.", ""]
    return "\n".join(lines)


def _codes_of(f: ObsFields, codec: ObsCodec) -> IntentCodes:
    """Representative intent codes of decoded observation fields (a value per present slot)."""
    n = len(f.da)
    n_loc = len(codec.layout.inventory.locations)
    none = np.full(n, -1, np.int64)
    da = np.where(f.da < len(codec.da_tags), f.da, -1)
    point = np.select([f.point == 1, f.point == 2], [0, n_loc], -1)
    return IntentCodes(da, np.where(f.slots[:, 0], 0, -1), np.where(f.slots[:, 1], 0, -1),
                       np.where(f.slots[:, 2], 0, -1), none, point, f.ho - 1)


# --------------------------------------------------------------------------- tables

#: results.csv columns of each metric beside its estimate, in order (docs/DATA_DICTIONARY.md).
STAT_SUFFIXES = ("ci_low", "ci_high", "n", "seed_min", "seed_max")


def results_frame(results: Sequence[Result], confidence: float) -> pd.DataFrame:
    """One row per (policy, condition): runs, and per metric its pooled estimate, interval bounds,
    units (episodes, responses, acts...) and the min and max of the runs' values."""
    rows = []
    for res in results:
        row: dict[str, Any] = {"policy": res.policy, "condition": res.condition, "runs": len(res.runs)}
        for m in METRICS:
            estimate, *stats_ = res.interval(m, confidence)
            row[m.key] = estimate
            row.update(zip((f"{m.key}_{x}" for x in STAT_SUFFIXES), (*stats_, *res.spread(m.key)), strict=True))
        rows.append(row)
    return pd.DataFrame(rows)


def _number(x: float, percent: bool) -> str:
    return f"{x * 100:.1f}" if percent else f"{x:.2f}"


def _cell(r: dict[str, Any], m: Metric) -> str:
    """`estimate [low, high] (min–max)`: the interval, then the runs' spread where they differ."""
    if math.isnan(r[m.key]):
        return "–"
    text = _number(r[m.key], m.percent)
    low, high = r[f"{m.key}_ci_low"], r[f"{m.key}_ci_high"]
    if not math.isnan(low):
        text += f" [{_number(low, m.percent)}, {_number(high, m.percent)}]"
    lo, hi = r[f"{m.key}_seed_min"], r[f"{m.key}_seed_max"]
    if r["runs"] > 1 and not math.isnan(lo):
        text += f" ({_number(lo, m.percent)}–{_number(hi, m.percent)})"
    return text


def results_markdown(frame: pd.DataFrame, corpus: str, cfg: EvalConfig, policies: dict[str, str],
                     expert: str) -> str:
    """The report: a heading naming the corpus, the synthetic-data note, two tables per condition."""
    lines = [f"# Policy evaluation — corpus `{corpus}`", "", f"> {SYNTHETIC_NOTE}", "",
             f"{cfg.episodes} episodes per run, {len(cfg.seeds)} runs (training seeds {list(cfg.seeds)} for "
             f"policies with `{{seed}}`; evaluation episodes seeded by eval seed {cfg.eval_seed}). Cells: estimate "
             f"over the pooled episodes of all runs [{cfg.confidence:.0%} interval: Wilson for rates, t over the "
             "episodes for means, percentile bootstrap over the episodes for wrong hand-overs] (min–max of the runs' values: the spread over training seeds). Rates in %. "
             "Moves = 2 × turns (one ELD and one HEL move per turn, as the seed counts). System and IM accuracy: "
             "a response is eligible when the corpus helpers of the held-out test sessions took that action in "
             f"its belief state and clean user act (at least {cfg.eligible_share:.0%} of the key's counts, "
             "first back-off level with evidence); responses whose key has no held-out evidence are unscored "
             "(Scored Responses = coverage; Full-key Evidence = share of the scored ones decided by their own "
             f"key). Expert Agreement: the response equals the corpus expert's (`{expert}`, fitted on the train "
             "and val sessions). A wrong hand-over is a refused one; first hand-over precision is over the "
             "dialogues with a hand-over; a repair is a rejected object or location answered by a question or "
             "a search.", ""]
    for cond, (_, label) in CONDITIONS.items():
        if not (frame["condition"] == cond).any():
            continue
        lines += [f"## {label[0].upper()}{label[1:]}", ""]
        for table, title in TABLES.items():
            metrics = [m for m in METRICS if m.table == table]
            lines += [f"{title}:", "", "| " + " | ".join(["Policy"] + [m.label for m in metrics]) + " |",
                      "|" + "|".join(["---"] + ["---:"] * len(metrics)) + "|"]
            for row in frame[frame["condition"] == cond].itertuples(index=False):
                r = row._asdict()
                lines.append(f"| {r['policy']} | " + " | ".join(_cell(r, m) for m in metrics) + " |")
            lines.append("")
    lines += ["Policies: " + ", ".join(f"`{n}` = `{s}`" for n, s in policies.items()), ""]
    return "\n".join(lines)


def results_json(results: Sequence[Result], frame: pd.DataFrame, meta: dict[str, Any]) -> str:
    by_key = {(r.policy, r.condition): r for r in results}
    out = []
    for row in frame.to_dict("records"):
        res = by_key[(row["policy"], row["condition"])]
        out.append({"policy": res.policy, "condition": res.condition, "runs": len(res.runs),
                    "metrics": {m.key: {"estimate": row[m.key], **{x: row[f"{m.key}_{x}"] for x in STAT_SUFFIXES},
                                        "values": [run[m.key] for run in res.runs]} for m in METRICS}})

    def clean(x: Any) -> Any:  # JSON has no NaN: null instead
        if isinstance(x, float) and math.isnan(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, list):
            return [clean(v) for v in x]
        return x

    return json.dumps(clean({**meta, "note": SYNTHETIC_NOTE, "results": out}), indent=1) + "\n"


# --------------------------------------------------------------------------- plots

#: results.png's panels: (metric key, title).
PLOTTED = (("success", "success rate"), ("turns", "avg. turns"), ("wrong_handovers", "wrong hand-overs / dialogue"),
           ("system_accuracy", "system accuracy"))


def plot_results(frame: pd.DataFrame, corpus: str, confidence: float = 0.95) -> bytes:
    """Bar charts of `PLOTTED` per policy and condition with the intervals as (asymmetric) error bars."""
    policies = list(dict.fromkeys(frame["policy"]))
    fig = new_figure(4.2 * len(PLOTTED), 3.8)
    axes = fig.subplots(1, len(PLOTTED))
    conditions = {c: v for c, v in CONDITIONS.items() if (frame["condition"] == c).any()}
    width = 0.8 / len(conditions)
    x = np.arange(len(policies))
    percent = {m.key: m.percent for m in METRICS}
    for ax, (key, label) in zip(axes, PLOTTED, strict=True):
        for i, (cond, (_, cond_label)) in enumerate(conditions.items()):
            sub = frame[frame["condition"] == cond].set_index("policy").reindex(policies)
            mean = sub[key].to_numpy(float)
            err = np.nan_to_num(np.stack([mean - sub[f"{key}_ci_low"].to_numpy(float),
                                          sub[f"{key}_ci_high"].to_numpy(float) - mean]))
            ax.bar(x + (i - (len(conditions) - 1) / 2) * width, mean, width, yerr=err, capsize=3,
                   label=cond_label)
        ax.set_xticks(x, policies, rotation=30, ha="right")
        ax.set_title(label)
        if percent[key]:
            ax.set_ylim(0, 1.05)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=8, bbox_to_anchor=(0.5, -0.14))
    fig.suptitle(f"Policy evaluation on corpus {corpus} (synthetic data; {confidence:.0%} intervals over the "
                 "pooled episodes: Wilson for rates, t for turns, bootstrap for hand-overs)", fontsize=10)
    return png_bytes(fig)


#: metrics.csv columns of the trainers, first present wins: DQN's training windows (success, turns,
#: reward per logged window), then DAgger's greedy checkpoint evaluation, then its rollouts.
CURVE_COLUMNS: dict[str, tuple[str, ...]] = {
    "loss": ("loss",), "reward": ("reward", "eval_reward", "rollout_reward"),
    "success": ("success", "eval_success", "rollout_success"), "turns": ("turns", "eval_turns", "rollout_turns"),
}


@dataclass
class Curve:
    """One training run family's metrics (one frame per training seed) and its algorithm."""

    name: str
    algo: str | None
    frames: list[pd.DataFrame]

    def series(self, what: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """(episode, mean, min, max over the training seeds) of a CURVE_COLUMNS entry, or None."""
        column = next((c for c in CURVE_COLUMNS[what] if all(c in f for f in self.frames)), None)
        if column is None:
            return None
        joined = pd.concat([f.set_index("episode")[column].rename(i) for i, f in enumerate(self.frames)], axis=1)
        values = joined.dropna().to_numpy(float)
        return joined.dropna().index.to_numpy(), values.mean(axis=1), values.min(axis=1), values.max(axis=1)


def load_curve(name: str, folder: str, seeds: Sequence[int]) -> Curve:
    """metrics.csv (and the algorithm from metrics.json) of a trainer's output folder; `{seed}` in
    the folder gives one run per training seed."""
    folders = [Path(folder.replace("{seed}", str(s))) for s in seeds] if "{seed}" in folder else [Path(folder)]
    frames, algo = [], None
    for f in folders:
        path = f / "metrics.csv"
        try:
            df = pd.read_csv(path)
        except FileNotFoundError:
            raise InputError(path, "training metrics not found") from None
        except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
            raise InputError(path, f"unreadable metrics table ({exc.__class__.__name__})") from None
        if "episode" not in df.columns:
            raise InputError(path, "metrics table lacks an `episode` column")
        frames.append(df)
        meta = f / "metrics.json"
        if meta.is_file():
            try:
                algo = json.loads(meta.read_text(encoding="utf-8")).get("algo", algo)
            except (json.JSONDecodeError, AttributeError):
                raise InputError(meta, "not a JSON object") from None
    return Curve(name, algo, frames)


def _band(ax: Any, series: tuple[np.ndarray, ...], label: str, color: str) -> Any:
    """The mean over seeds as a line, their range as a shaded band."""
    x, mean, low, high = series
    (line,) = ax.plot(x, mean, color=color, label=label)
    if (high > low).any():
        ax.fill_between(x, low, high, color=color, alpha=0.2)
    return line


def plot_curve(curve: Curve) -> bytes:
    """The seed's training figures: (a) loss [+ average reward], (b) success rate + average turns."""
    fig = new_figure(10, 3.6)
    ax_a, ax_b = fig.subplots(1, 2)
    for ax, (left, right) in ((ax_a, ("loss", "reward")), (ax_b, ("success", "turns"))):
        handles = []
        first = curve.series(left)
        if first is not None:
            handles.append(_band(ax, first, left, "tab:blue"))
            ax.set_ylabel(left)
        second = curve.series(right)
        if second is not None:
            twin = ax.twinx()
            handles.append(_band(twin, second, right, "tab:orange"))
            twin.set_ylabel(right)
        ax.set_xlabel("episode")
        if handles:
            ax.legend(handles=handles, labels=[h.get_label() for h in handles], fontsize=8, loc="best")
    runs = len(curve.frames)
    fig.suptitle(f"{curve.name} ({curve.algo or 'training'}; {runs} seed{'s' if runs > 1 else ''}"
                 f"{', mean and range over seeds' if runs > 1 else ''}; synthetic data)", fontsize=10)
    return png_bytes(fig)


def plot_warm_vs_cold(curves: Sequence[Curve]) -> bytes:
    """Success rate per episode of several DQN runs (with vs without the DAgger warm-up)."""
    fig = new_figure(6.5, 3.8)
    ax = fig.subplots()
    for i, curve in enumerate(curves):
        series = curve.series("success")
        if series is not None:
            _band(ax, series, curve.name, f"C{i}")
    ax.set_xlabel("episode")
    ax.set_ylabel("success rate")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=8)
    ax.set_title("Warm-up vs no warm-up (synthetic data; mean and range over seeds)", fontsize=10)
    return png_bytes(fig)


# --------------------------------------------------------------------------- CLI

def write_outputs(folder: Path, results: Sequence[Result], cfg: EvalConfig, meta: dict[str, Any],
                  curves: Sequence[Curve], table: str | None = None) -> pd.DataFrame:
    """results.csv / .json / .md / .png, the policy table and the curve plots into `folder`."""
    frame = results_frame(results, cfg.confidence)
    if table is not None:
        atomic_write_text(table, folder / "policy_table.md")
    atomic_write_text(frame.to_csv(index=False), folder / "results.csv")
    atomic_write_text(results_json(results, frame, meta), folder / "results.json")
    atomic_write_text(results_markdown(frame, meta["corpus"], cfg, meta["policies"], meta["expert"]),
                      folder / "results.md")
    atomic_write_bytes(plot_results(frame, meta["corpus"], cfg.confidence), folder / "results.png")
    for curve in curves:
        atomic_write_bytes(plot_curve(curve), folder / f"curves_{curve.name}.png")
    rl_curves = [c for c in curves if c.algo != "dagger"]
    if len(rl_curves) >= 2:
        atomic_write_bytes(plot_warm_vs_cold(rl_curves), folder / "warm_vs_cold.png")
    return frame


def load_end_to_end(args: argparse.Namespace, inventory: Inventory) -> EndToEndPerception | None:
    """The end-to-end perception hook when --da-model and --extractor are both given (with --tables)."""
    given = [args.da_model, args.extractor]
    if not any(given):
        return None
    if not all(given) or args.tables is None:
        raise InputError("command line", "the end-to-end condition needs --da-model, --extractor and --tables")
    from corpus_tools.perception.end_to_end import EndToEndPerception
    from corpus_tools.perception.utterances import UtterancePool

    return EndToEndPerception(UtterancePool.held_out(args.tables, inventory, args.splits), args.da_model,
                              args.extractor)


def run(args: argparse.Namespace) -> int:
    import torch

    from corpus_tools.policy.policies import CorpusExpert, load_policy

    torch.set_num_threads(1)  # Q-network inference on small batches: one thread (see ENVIRONMENT.md)
    cfg = load_settings(EvalConfig, args)
    inventory = load_corpus_config(args.config).inventory
    layout = ObservationLayout(inventory)
    expert = CorpusExpert.load(args.expert, layout)
    if args.tables is None:
        raise InputError("--tables", "the eligible sets come from the held-out test sessions of the processed tables: "
                                     "give --tables (and --splits)")
    reference = Reference(expert, CorpusExpert.from_tables(args.tables, inventory, args.splits, ("test",)),
                          cfg.eligible_share)
    entries = [PolicyEntry(n, s) for n, s in parse_named(args.policy, "policy")] or [
        PolicyEntry("random", "random"), PolicyEntry("rule", "rule"), PolicyEntry("exhaustive", "exhaustive"),
        PolicyEntry("expert", f"expert:{args.expert}")]
    models = {e.name: [load_policy(e.spec_for(s), layout) for s in cfg.seeds] if e.per_seed
              else [load_policy(e.spec, layout)] for e in entries}
    curves = [load_curve(n, d, cfg.seeds) for n, d in parse_named(args.curves, "curves")]
    user, _ = load_user(args.simulator, inventory)
    study_policy = args.study_policy or entries[-1].name
    if args.as_study is not None and (args.as_study < 1 or args.study_trials < 1 or study_policy not in models):
        raise InputError("--as-study", "N_SUBJECTS and --study-trials must be >= 1 and --study-policy a --policy name")
    out: Path = args.out
    check_output_dir(out, STAGE)
    settings = {"config": dataclasses.asdict(cfg), "policies": {e.name: e.spec for e in entries},
                "expert": str(args.expert), "simulator": str(args.simulator), "corpus": args.corpus,
                "inventory": dataclasses.asdict(inventory), "tables": str(args.tables), "splits": str(args.splits)}
    meta = {"corpus": args.corpus, "config_hash": config_hash(settings), "expert": str(args.expert),
            "eligible_sets": {"tables": str(args.tables), "splits": str(args.splits) if args.splits else None,
                              "sessions": "test", "rows": reference.heldout.n_rows},
            "simulator": str(args.simulator) if args.simulator else None,
            "policies": {e.name: e.spec for e in entries},
            "conditions": {k: {"noise": v[0], "label": v[1], "rates": NOISE_PRESETS[v[0]]}
                           for k, v in CONDITIONS.items() if k != "end-to-end" or args.da_model},
            "config": json.loads(json.dumps(dataclasses.asdict(cfg), default=str))}
    end_to_end = load_end_to_end(args, inventory)
    results, seen = evaluate_policies(models, reference, cfg, inventory, user, progress=True, end_to_end=end_to_end)
    table = policy_table(seen, models, reference, cfg)
    with staged_dir(out, STAGE) as tmp:
        frame = write_outputs(tmp, results, cfg, meta, curves, table)
        if args.as_study is not None:
            noisy, model = with_noise(cfg.env, "user-study"), models[study_policy][0]
            trials = simulate_subjects(lambda seed, rng: run_policy(model, reference, [seed], noisy, inventory, user, rng),
                                       args.as_study, args.study_trials,
                                       episode_seeds(cfg.eval_seed, len(cfg.seeds), cfg.episodes)[0])
            atomic_write_text(trials.to_csv(index=False), tmp / "trials.csv")
        if cfg.record_episodes:
            record_seed = episode_seeds(cfg.eval_seed, 0, 1)[0]
            for name, policy_models in models.items():
                record_episodes(policy_models[0], tmp / "mcap" / f"{name}.mcap", episodes=cfg.record_episodes,
                                seed=record_seed, corpus=args.corpus, env_config=with_noise(cfg.env, "user-study"),
                                inventory=inventory, user=user,
                                metadata={"config_hash": meta["config_hash"], "policy": name, "noise": "user-study"})
    noisy = frame[frame["condition"] == "user-study"].set_index("policy")
    log.info("evaluate: %d policies x %d runs x %d episodes x %d conditions on corpus %s; user-study success %s -> %s",
             len(entries), len(cfg.seeds), cfg.episodes, len(set(frame["condition"])), args.corpus,
             {p: round(float(v), 3) for p, v in noisy["success"].items()}, out)
    return 0
