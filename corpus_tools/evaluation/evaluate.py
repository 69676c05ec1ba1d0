"""Evaluate HEL policies with the columns of the seed's Tables I and II.

Every policy plays the same seeded episodes under each perception condition (clean, user-study
noise, deaf, end to end with --da-model / --extractor / --tables, and the oracle ablation); each
metric is the mean over the runs with a 95 % t-interval. SPEC is a `policies.load_policy` spec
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
from dataclasses import dataclass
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
from corpus_tools.evaluation.runlog import RunLog, RunLogger
from corpus_tools.evaluation.settings import EvalConfig
from corpus_tools.evaluation.study import simulate_subjects
from corpus_tools.policy.policies import CorpusExpert, group_actor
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


@dataclass(frozen=True)
class Metric:
    """A reported column: its key in the run summaries, its table label, shown as a percentage?"""

    key: str
    label: str
    percent: bool


#: Columns in the order of the seed's Tables I and II, then ours.
METRICS: tuple[Metric, ...] = (
    Metric("turns", "Avg. #Turns", False), Metric("moves", "Avg. #Moves", False),
    Metric("success", "Success Rate", True), Metric("system_accuracy", "System Acc.", True),
    Metric("agreement", "Expert Agreement", True), Metric("verify_rate", "Verifications", True),
    Metric("da_error_rate", "DA Errors (measured)", True), Metric("slot_error_rate", "Slot Errors (measured)", True),
    Metric("ssre_rate", "SSREs", True), Metric("wrong_da_rate", "Wrong DAs", True),
    Metric("wrong_point_rate", "Wrong Pointing", True), Metric("im_accuracy", "IM Acc.", True),
    Metric("im_share_non_eligible", "IM Contribution to Non-elig. Responses", True),
    Metric("illegal_rate", "Illegal Actions", True), Metric("reward", "Avg. Reward", False),
    Metric("perceived_correctly", "Inputs Perceived Correctly", True),
)


def episode_seeds(eval_seed: int, run: int, episodes: int) -> list[int]:
    """Reset seeds of the episodes of run `run` (the same for every policy and condition)."""
    base = EVAL_SEED_BASE + eval_seed * 2**32 + run * episodes
    return list(range(base, base + episodes))


# --------------------------------------------------------------------------- one run

def _ratio(num: float, den: float) -> float:
    return float(num / den) if den else float("nan")


def summarise(run: RunLog) -> dict[str, float]:
    """The metrics of one run (docs/ARCHITECTURE.md, "evaluate")."""
    eligible, ok = run.eligible.astype(bool), run.perceived_ok.astype(bool)
    non_eligible = ~eligible
    turns = float(np.mean(run.turns))
    return {"turns": turns, "moves": 2.0 * turns, "success": float(np.mean(run.success)),
            "system_accuracy": _ratio(eligible.sum(), len(eligible)),
            "agreement": _ratio(run.agree.sum(), len(run.agree)),
            "verify_rate": _ratio(np.isin(run.actions, VERIFY_ACTIONS).sum(), len(run.actions)),
            "da_error_rate": _ratio(run.errors["da"], run.errors["speech"]),
            "slot_error_rate": _ratio(run.errors["slots"], run.errors["acts"]),
            **run.tally.rates(),
            "im_accuracy": _ratio((eligible & ok).sum(), ok.sum()),
            "im_share_non_eligible": _ratio((non_eligible & ok).sum(), non_eligible.sum()),
            "illegal_rate": _ratio(run.illegal.sum(), len(run.illegal)),
            "reward": float(np.mean(run.reward)),
            "perceived_correctly": _ratio(ok.sum(), len(ok))}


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


def run_policy(policy: Policy, expert: CorpusExpert, seeds: Sequence[int], env_config: EnvConfig,
               inventory: Inventory | None = None, user: UserPolicy | None = None,
               rng: np.random.Generator | None = None, condition: str = "clean",
               end_to_end: EndToEndPerception | None = None, eligible_share: float = 0.2) -> RunLog:
    """Play one episode per seed with `policy` (batched, no autoreset) and score every HEL
    response against `expert` on the clean input (`info["clean_state"]` with the clean act).
    Perception follows the condition (noise at `env_config`'s rates, silence, or end to end),
    applied through the environment's perceive hook; the error module is switched off."""
    run = Run(policy, seeds, rng if rng is not None else np.random.default_rng(0))
    return run_policies([run], expert, env_config, inventory, user, condition, end_to_end, eligible_share)[0]


def run_policies(runs: Sequence[Run], expert: CorpusExpert, env_config: EnvConfig,
                 inventory: Inventory | None = None, user: UserPolicy | None = None, condition: str = "clean",
                 end_to_end: EndToEndPerception | None = None, eligible_share: float = 0.2,
                 observation_keys: bool = True) -> list[RunLog]:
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
    logger = RunLogger(expert, bounds, env.obs_layout, eligible_share, observation_keys)
    rollout(env, group_actor([r.policy for r in runs], [r.rng for r in runs], bounds), [logger],
            seed=[s for r in runs for s in r.seeds])
    return logger.run_logs([p.tally for p in perceptions])


# --------------------------------------------------------------------------- intervals and the whole evaluation

def mean_ci(values: Sequence[float], confidence: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high): the t-interval of the mean over the finite values (NaN ones dropped).
    One value gives NaN bounds; identical values give a zero-width interval."""
    x = np.asarray([v for v in values if v is not None and not math.isnan(v)], dtype=np.float64)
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
    """One policy under one condition: the metrics of every run."""

    policy: str
    condition: str
    runs: list[dict[str, float]]

    def interval(self, key: str, confidence: float) -> tuple[float, float, float]:
        return mean_ci([r[key] for r in self.runs], confidence)


def evaluate_policies(policies: dict[str, list[Policy]], expert: CorpusExpert, cfg: EvalConfig,
                      inventory: Inventory | None = None, user: UserPolicy | None = None,
                      progress: bool = False, end_to_end: EndToEndPerception | None = None,
                      ) -> tuple[list[Result], dict[int, int]]:
    """Every policy (one model per run, or the same model for every run) on the same episodes,
    under every condition of CONDITIONS (end to end only with `end_to_end`). Also returns the
    observation keys seen under the user-study noise with their counts (the policy table's rows)."""
    inv = inventory or Inventory()
    n_runs = len(cfg.seeds)
    conditions = [c for c in CONDITIONS if c != "end-to-end" or end_to_end is not None]
    results = {(name, cond): Result(name, cond, []) for name in policies for cond in conditions}
    seen: dict[int, int] = {}
    for cond in progress_bar(conditions, desc="evaluate", unit="condition", enabled=progress):
        ci = list(CONDITIONS).index(cond)
        jobs = [(name, k) for name in policies for k in range(n_runs)]
        runs = [Run(policies[name][k] if len(policies[name]) == n_runs else policies[name][0],
                    episode_seeds(cfg.eval_seed, k, cfg.episodes), np.random.default_rng([cfg.eval_seed, k, ci]))
                for name, k in jobs]
        logs = run_policies(runs, expert, with_noise(cfg.env, CONDITIONS[cond][0]), inv, user, cond, end_to_end,
                            cfg.eligible_share, observation_keys=cond == "user-study")
        for (name, _), run in zip(jobs, logs, strict=True):
            results[(name, cond)].runs.append(summarise(run))
            if cond == "user-study":
                for key, count in run.keys.items():
                    seen[key] = seen.get(key, 0) + count
    return list(results.values()), seen


def policy_table(seen: dict[int, int], policies: dict[str, list[Policy]], expert: CorpusExpert,
                 cfg: EvalConfig) -> str:
    """Markdown: for the most frequent belief states and perceived acts seen under the user-study
    noise (and every one where a policy verifies), each policy's greedy action (its first model)
    beside the expert's and the eligible set: the paper's interpretability claim made concrete."""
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
    eligible = expert.eligible(obs, cfg.eligible_share)
    names = list(shown)
    lines = ["# Policy table (belief state x perceived act -> action)", "", f"> {SYNTHETIC_NOTE}", "",
             f"The {min(cfg.table_rows, len(keys))} most frequent of the {len(keys)} (belief state, perceived "
             "act) keys the policies met under the user-study noise, and every key where a policy verifies "
             "(verify_type / verify_location). `eligible` = the actions corpus helpers took there with at least "
             f"{cfg.eligible_share:.0%} of the key's counts (the expert's back-off applies).", "",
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
                     f"{', '.join(ACTION_NAMES[a] for a in np.flatnonzero(eligible[i]))} | " + " | ".join(cells) + " |")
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

def results_frame(results: Sequence[Result], confidence: float) -> pd.DataFrame:
    """One row per (policy, condition): runs, and per metric its mean and interval bounds."""
    rows = []
    for res in results:
        row: dict[str, Any] = {"policy": res.policy, "condition": res.condition, "runs": len(res.runs)}
        for m in METRICS:
            mean, low, high = res.interval(m.key, confidence)
            row.update({m.key: mean, f"{m.key}_ci_low": low, f"{m.key}_ci_high": high})
        rows.append(row)
    return pd.DataFrame(rows)


def _cell(mean: float, low: float, high: float, percent: bool) -> str:
    if math.isnan(mean):
        return "–"
    scale, digits = (100.0, 1) if percent else (1.0, 2)
    text = f"{mean * scale:.{digits}f}"
    if not math.isnan(low):
        text += f" ± {(high - low) / 2 * scale:.{digits}f}"
    return text + (" %" if percent else "")


def results_markdown(frame: pd.DataFrame, corpus: str, cfg: EvalConfig, policies: dict[str, str],
                     expert: str) -> str:
    """The report: a heading naming the corpus, the synthetic-data note, one table per condition."""
    lines = [f"# Policy evaluation — corpus `{corpus}`", "", f"> {SYNTHETIC_NOTE}", "",
             f"{cfg.episodes} episodes per run, {len(cfg.seeds)} runs (training seeds {list(cfg.seeds)} for "
             f"policies with `{{seed}}`; evaluation episodes seeded by eval seed {cfg.eval_seed}); cells are "
             f"mean ± half-width of the {cfg.confidence:.0%} t-interval over the runs. Moves = 2 × turns "
             f"(one ELD and one HEL move per turn, as the seed counts). Eligible = the expert's action "
             f"(`{expert}`) on the clean input.", ""]
    header = ["Policy"] + [m.label for m in METRICS]
    for cond, (_, label) in CONDITIONS.items():
        if not (frame["condition"] == cond).any():
            continue
        lines += [f"## {label.capitalize()}", "", "| " + " | ".join(header) + " |",
                  "|" + "|".join(["---"] + ["---:"] * len(METRICS)) + "|"]
        for row in frame[frame["condition"] == cond].itertuples(index=False):
            r = row._asdict()
            cells = [_cell(r[m.key], r[f"{m.key}_ci_low"], r[f"{m.key}_ci_high"], m.percent) for m in METRICS]
            lines.append(f"| {r['policy']} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["Policies: " + ", ".join(f"`{n}` = `{s}`" for n, s in policies.items()), ""]
    return "\n".join(lines)


def results_json(results: Sequence[Result], frame: pd.DataFrame, meta: dict[str, Any]) -> str:
    by_key = {(r.policy, r.condition): r for r in results}
    out = []
    for row in frame.to_dict("records"):
        res = by_key[(row["policy"], row["condition"])]
        out.append({"policy": res.policy, "condition": res.condition, "runs": len(res.runs),
                    "metrics": {m.key: {"mean": row[m.key], "ci_low": row[f"{m.key}_ci_low"],
                                        "ci_high": row[f"{m.key}_ci_high"],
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

def plot_results(frame: pd.DataFrame, corpus: str) -> bytes:
    """Bar charts of success, turns and system accuracy per policy (both conditions) with the
    interval as error bars."""
    policies = list(dict.fromkeys(frame["policy"]))
    fig = new_figure(4.2 * 3, 3.8)
    axes = fig.subplots(1, 3)
    conditions = {c: v for c, v in CONDITIONS.items() if (frame["condition"] == c).any()}
    width = 0.8 / len(conditions)
    x = np.arange(len(policies))
    for ax, key, label in zip(axes, ("success", "turns", "system_accuracy"),
                              ("success rate", "avg. turns", "system accuracy"), strict=True):
        for i, (cond, (_, cond_label)) in enumerate(conditions.items()):
            sub = frame[frame["condition"] == cond].set_index("policy").reindex(policies)
            mean = sub[key].to_numpy(float)
            err = np.nan_to_num((sub[f"{key}_ci_high"] - sub[f"{key}_ci_low"]).to_numpy(float) / 2)
            ax.bar(x + (i - (len(conditions) - 1) / 2) * width, mean, width, yerr=err, capsize=3,
                   label=cond_label)
        ax.set_xticks(x, policies, rotation=30, ha="right")
        ax.set_title(label)
        if key != "turns":
            ax.set_ylim(0, 1.05)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=8, bbox_to_anchor=(0.5, -0.14))
    fig.suptitle(f"Policy evaluation on corpus {corpus} (synthetic data; 95 % intervals over runs)", fontsize=10)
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
    atomic_write_bytes(plot_results(frame, meta["corpus"]), folder / "results.png")
    for curve in curves:
        atomic_write_bytes(plot_curve(curve), folder / f"curves_{curve.name}.png")
    rl_curves = [c for c in curves if c.algo != "dagger"]
    if len(rl_curves) >= 2:
        atomic_write_bytes(plot_warm_vs_cold(rl_curves), folder / "warm_vs_cold.png")
    return frame


def load_end_to_end(args: argparse.Namespace, inventory: Inventory) -> EndToEndPerception | None:
    """The end-to-end perception hook when --da-model, --extractor and --tables are all given."""
    given = [args.da_model, args.extractor, args.tables]
    if not any(given):
        return None
    if not all(given):
        raise InputError("command line", "the end-to-end condition needs --da-model, --extractor and --tables")
    from corpus_tools.perception.end_to_end import EndToEndPerception, UtterancePool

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
    entries = [PolicyEntry(n, s) for n, s in parse_named(args.policy, "policy")] or [
        PolicyEntry("random", "random"), PolicyEntry("rule", "rule"), PolicyEntry("expert", f"expert:{args.expert}")]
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
                "inventory": dataclasses.asdict(inventory)}
    meta = {"corpus": args.corpus, "config_hash": config_hash(settings), "expert": str(args.expert),
            "simulator": str(args.simulator) if args.simulator else None,
            "policies": {e.name: e.spec for e in entries},
            "conditions": {k: {"noise": v[0], "label": v[1], "rates": NOISE_PRESETS[v[0]]}
                           for k, v in CONDITIONS.items() if k != "end-to-end" or args.da_model},
            "config": json.loads(json.dumps(dataclasses.asdict(cfg), default=str))}
    end_to_end = load_end_to_end(args, inventory)
    results, seen = evaluate_policies(models, expert, cfg, inventory, user, progress=True, end_to_end=end_to_end)
    table = policy_table(seen, models, expert, cfg)
    with staged_dir(out, STAGE) as tmp:
        frame = write_outputs(tmp, results, cfg, meta, curves, table)
        if args.as_study is not None:
            noisy, model = with_noise(cfg.env, "user-study"), models[study_policy][0]
            trials = simulate_subjects(lambda seed, rng: run_policy(model, expert, [seed], noisy, inventory, user, rng),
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
