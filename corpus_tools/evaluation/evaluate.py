"""Evaluate HEL policies with the columns of the seed's Tables I and II.

    corpus-tools evaluate --policy NAME=SPEC [--policy ...] --expert EXPERT_JSON --out DIR
                          [--simulator MODEL_DIR] [--episodes N] [--seeds 0 1 2] [--eval-seed S]
                          [--record-episodes K] [--curves NAME=DIR ...] [--corpus NAME] [--config YAML]

SPEC is a `policies.load_policy` spec (random | rule | expert:PATH | qnet:PATH). A
trained policy is named once with `{seed}` in its path
(`dqn_warm=qnet:models/x/dqn_s{seed}/final`) and loaded once per training seed.

Protocol. Every policy plays the same episodes: run k (k = 0 .. len(seeds) - 1)
resets the batched environment's slots with the seeds `episode_seeds(eval_seed, k,
episodes)`, once with clean perception and once with the user-study perception
noise (`record.NOISE_PRESETS`). A `{seed}` policy plays run k with its k-th
training seed's checkpoint; any other policy plays every run with the same model.
Each metric is the mean over the runs with a 95 % t-interval (scipy.stats.t), so
for trained policies the interval covers training and evaluation variance, for
fixed ones evaluation variance. The error module is off during evaluation.

Metrics (per run; turn = one ELD act + HEL's response):

- turns: mean turns per episode (failed episodes count their M turns); moves = 2 x
  turns, as the seed counts (6.3 turns = 12.6 moves: one ELD and one HEL move per turn);
- success: share of episodes ending with the goal object handed over within M turns;
- reward: mean episode return; illegal_rate: share of HEL actions whose preconditions fail;
- system_accuracy: share of HEL responses that are *eligible*, i.e. equal to the expert's
  action on the clean input: the state HEL would hold had ELD's act been perceived
  correctly (same history, `record.clean_state`) with the clean act;
- im_accuracy: eligible share among the turns whose input (ELD's act) was perceived
  correctly; im_share_non_eligible: non-eligible responses to correctly perceived inputs
  / all non-eligible responses (the seed's "IM contribution to non-eligible responses");
- ssre_rate, wrong_da_rate, wrong_point_rate: the noise actually injected
  (`record.NoiseTally`: per speech act, per speech act without SSRE, per pointing act);
  perceived_correctly: share of ELD acts perceived without any change.

Outputs in DIR (built beside it and renamed into place): results.csv, results.json,
results.md (Markdown tables per perception condition), results.png (success, turns and
system accuracy per policy with the intervals), mcap/<policy>.mcap (K recorded episodes
per policy under the user-study noise, the first episodes of run 0, through
`record.record_episodes`; a `{seed}` policy's first training seed), and for each
`--curves NAME=DIR` (a DAgger / DQN output folder with metrics.csv; `{seed}` allowed)
curves_<NAME>.png (loss [+ reward] and success + turns per episode; mean and range over the
training seeds) and, for two or more non-DAgger curves, warm_vs_cold.png (success per episode). Every number comes from
simulated dialogues (synthetic data), never from the seed's user study.
"""

from __future__ import annotations

import argparse
import dataclasses
import io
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
from tqdm import tqdm

from corpus_tools.core.config import (
    Inventory,
    config_hash,
    load_corpus_config,
    load_yaml,
    section_from_dict,
)
from corpus_tools.core.errors import InputError
from corpus_tools.core.spec import IntentCodec, IntentCodes
from corpus_tools.core.tables import (
    atomic_write_bytes,
    atomic_write_text,
    check_output_dir,
    staged_dir,
)
from corpus_tools.dialogue.belief import Goal, Hypotheses, clean_state
from corpus_tools.dialogue.features import HEL_NONE, ObservationLayout
from corpus_tools.env.find_task import LEGAL, BatchedFindTaskEnv, EnvConfig
from corpus_tools.env.noise import (
    NOISE_PRESETS,
    NoiseTally,
    NoisyPerception,
    with_noise,
)
from corpus_tools.evaluation.record import record_episodes
from corpus_tools.simulator.usermodel import UserPolicy, load_user

if TYPE_CHECKING:
    from corpus_tools.policy.policies import Policy

log = logging.getLogger(__name__)

STAGE = "evaluate"

#: Perception conditions: name -> (NOISE_PRESETS key, label).
CONDITIONS: dict[str, tuple[str, str]] = {
    "clean": ("none", "clean perception"),
    "user-study": ("user-study", "perception noise at the user-study rates"),
}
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
    Metric("ssre_rate", "SSREs", True), Metric("wrong_da_rate", "Wrong DAs", True),
    Metric("wrong_point_rate", "Wrong Pointing", True), Metric("im_accuracy", "IM Acc.", True),
    Metric("im_share_non_eligible", "IM Contribution to Non-elig. Responses", True),
    Metric("illegal_rate", "Illegal Actions", True), Metric("reward", "Avg. Reward", False),
    Metric("perceived_correctly", "Inputs Perceived Correctly", True),
)


@dataclass(frozen=True)
class EvalConfig:
    """Evaluation settings (YAML section `evaluate:`; the command line overrides).

    episodes: episodes per run and condition. seeds: training seeds ({seed} policies) = the
    number of runs. eval_seed: picks the episodes (`episode_seeds`). record_episodes: MCAP
    episodes per policy (0: none). confidence: of the t-intervals. env: the environment
    (EnvConfig; YAML mapping as in the trainers' `env:`); the noise rates are set per condition
    and the error module is switched off.
    """

    episodes: int = 1000
    seeds: tuple[int, ...] = (0, 1, 2)
    eval_seed: int = 0
    record_episodes: int = 5
    confidence: float = 0.95
    env: EnvConfig = field(default_factory=EnvConfig)

    def __post_init__(self) -> None:
        if (self.episodes < 1 or not self.seeds or len(set(self.seeds)) != len(self.seeds) or self.record_episodes < 0
                or not 0 < self.confidence < 1):
            raise ValueError("episodes must be >= 1, seeds non-empty and distinct (a repeated run would narrow the "
                             "intervals), record_episodes >= 0, confidence in (0, 1)")

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None, source: object = "<config>") -> EvalConfig:
        return section_from_dict(cls, data, source, section="evaluate")


def episode_seeds(eval_seed: int, run: int, episodes: int) -> list[int]:
    """Reset seeds of the episodes of run `run` (the same for every policy and condition)."""
    base = EVAL_SEED_BASE + eval_seed * 2**32 + run * episodes
    return list(range(base, base + episodes))


# --------------------------------------------------------------------------- one run

@dataclass
class RunLog:
    """What one run recorded: per HEL response (eligible, input perceived correctly, illegal),
    per episode (success, turns, return) and the noise tally."""

    eligible: np.ndarray
    perceived_ok: np.ndarray
    illegal: np.ndarray
    success: np.ndarray
    turns: np.ndarray
    reward: np.ndarray
    tally: NoiseTally = field(default_factory=NoiseTally)


def _ratio(num: float, den: float) -> float:
    return float(num / den) if den else float("nan")


def summarise(run: RunLog) -> dict[str, float]:
    """The metrics of one run (module docstring)."""
    eligible, ok = run.eligible.astype(bool), run.perceived_ok.astype(bool)
    non_eligible = ~eligible
    turns = float(np.mean(run.turns))
    return {"turns": turns, "moves": 2.0 * turns, "success": float(np.mean(run.success)),
            "system_accuracy": _ratio(eligible.sum(), len(eligible)),
            **run.tally.rates(),
            "im_accuracy": _ratio((eligible & ok).sum(), ok.sum()),
            "im_share_non_eligible": _ratio((non_eligible & ok).sum(), non_eligible.sum()),
            "illegal_rate": _ratio(run.illegal.sum(), len(run.illegal)),
            "reward": float(np.mean(run.reward)),
            "perceived_correctly": _ratio(ok.sum(), len(ok))}


class _Probe:
    """The batched environment's perceive hook during a run: applies the perception noise and
    keeps, per call, HEL's hypotheses and last action just before the act is integrated
    together with the clean and perceived codes (what the clean input needs)."""

    def __init__(self, perception: NoisyPerception) -> None:
        self.perception = perception
        self.env: BatchedFindTaskEnv | None = None
        self.calls: list[tuple[np.ndarray, np.ndarray, IntentCodes, IntentCodes]] = []

    def __call__(self, clean: IntentCodes, rng: np.random.Generator) -> IntentCodes:
        perceived = self.perception.batch(clean, rng)
        self.calls.append((self.env.hyp.copy(), self.env.last_hel.copy(), clean, perceived))
        return perceived

    def take(self, n_rows: int) -> tuple[np.ndarray, np.ndarray, IntentCodes, IntentCodes]:
        """The single call of the last reset/step, which perceived `n_rows` acts."""
        if len(self.calls) != 1 or len(self.calls[0][2].da) != n_rows:
            raise RuntimeError("the environment's perceive hook was not called once for the responding episodes")
        return self.calls.pop()


class _CleanInput:
    """Clean observations and masks: the state HEL would hold had the act been perceived
    correctly, with the clean act (decoded rows go through the shared update rules)."""

    def __init__(self, env: BatchedFindTaskEnv) -> None:
        self.env = env
        self.inv = env.inventory
        self.codec = IntentCodec(self.inv)
        self.layout = env.obs_layout

    def _hyp(self, row: np.ndarray) -> Hypotheses:
        inv = self.inv
        t, a, loc, obj = (int(x) for x in row)
        return Hypotheses(inv.types[t] if t >= 0 else None, inv.attributes[a] if a >= 0 else None,
                          inv.locations[loc] if loc >= 0 else None, inv.objects[obj] if obj >= 0 else None)

    def __call__(self, rows: np.ndarray, info: dict, call: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(clean obs, clean masks, perceived-correctly flags) for the episodes `rows`."""
        pre, last_hel, clean, perceived = call
        ok = np.all([c == p for c, p in zip(clean, perceived, strict=True)], axis=0)
        state = info["state"][rows].copy()
        inv = self.inv
        for j in np.flatnonzero(~ok):
            r = rows[j]
            goal = Goal.from_object(inv.objects[int(info["goal_obj"][r])], inv.locations[int(self.env.goal_loc[r])],
                                    inv)
            last = int(last_hel[r])
            state[j] = clean_state(self._hyp(pre[r]), self.codec.decode(tuple(c[j] for c in clean)),
                                   None if last == HEL_NONE else last, goal,
                                   inv.locations[int(info["belief"][r])], inv)
        masks = LEGAL[:, state[:, 0], state[:, 1], state[:, 2]].T.astype(np.int8)
        return self.layout.encode_batch(state, clean), masks, ok


def run_policy(policy: Policy, expert: Policy, seeds: Sequence[int], env_config: EnvConfig,
               inventory: Inventory | None = None, user: UserPolicy | None = None,
               rng: np.random.Generator | None = None) -> RunLog:
    """Play one episode per seed with `policy` (batched, no autoreset) and score every HEL
    response against `expert` on the clean input. Perception noise follows `env_config`'s
    rates, applied through the environment's perceive hook; the error module is switched off."""
    inv = inventory or Inventory()
    cfg = dataclasses.replace(env_config, error_rate=0.0)
    perception = NoisyPerception.from_config(cfg, inv)
    probe = _Probe(perception)  # also with zero rates, so the tally counts the acts
    env = BatchedFindTaskEnv(len(seeds), dataclasses.replace(cfg, ssre=0.0, wrong_da=0.0, wrong_point=0.0),
                             inv, user, perceive=probe, autoreset=False)
    probe.env = env
    rng = rng if rng is not None else np.random.default_rng(0)
    clean_input = _CleanInput(env)
    n = env.n
    obs, info = env.reset(seed=list(seeds))
    all_rows = np.arange(n)
    clean_obs, clean_mask, ok = (np.zeros((n, env.obs_layout.size), np.float32),
                                 np.zeros((n, LEGAL.shape[0]), np.int8), np.zeros(n, bool))
    clean_obs[:], clean_mask[:], ok[:] = clean_input(all_rows, info, probe.take(n))
    logs: dict[str, list[np.ndarray]] = {"eligible": [], "ok": [], "illegal": []}
    success, reward = np.zeros(n, bool), np.zeros(n)
    while env.active.any():
        rows = np.flatnonzero(env.active)
        actions = np.zeros(n, np.int64)
        actions[rows] = policy.act(obs[rows], info["action_mask"][rows], rng)
        reference = np.asarray(expert.act(clean_obs[rows], clean_mask[rows], rng))
        obs, r, term, _, info = env.step(actions)
        logs["eligible"].append(actions[rows] == reference)
        logs["ok"].append(ok[rows])
        logs["illegal"].append(info["illegal"][rows])
        reward += r
        success |= term
        responding = rows[~term[rows]]
        if len(responding):
            clean_obs[responding], clean_mask[responding], ok[responding] = clean_input(
                responding, info, probe.take(len(responding)))
        elif probe.calls:
            raise RuntimeError("the perceive hook was called although no episode responded")
    cat = {k: np.concatenate(v) if v else np.zeros(0, bool) for k, v in logs.items()}
    return RunLog(cat["eligible"], cat["ok"], cat["illegal"], success, info["turn"].copy(), reward, perception.tally)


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


def evaluate_policies(policies: dict[str, list[Policy]], expert: Policy, cfg: EvalConfig,
                      inventory: Inventory | None = None, user: UserPolicy | None = None,
                      progress: bool = False) -> list[Result]:
    """Every policy (one model per run, or the same model for every run) on the same episodes,
    under every condition of CONDITIONS."""
    inv = inventory or Inventory()
    n_runs = len(cfg.seeds)
    jobs = [(name, cond, k) for name in policies for cond in CONDITIONS for k in range(n_runs)]
    results = {(name, cond): Result(name, cond, []) for name in policies for cond in CONDITIONS}
    for name, cond, k in tqdm(jobs, desc="evaluate", unit="run", disable=not progress):
        models = policies[name]
        model = models[k] if len(models) == n_runs else models[0]
        ci = list(CONDITIONS).index(cond)
        run = run_policy(model, expert, episode_seeds(cfg.eval_seed, k, cfg.episodes),
                         with_noise(cfg.env, CONDITIONS[cond][0]), inv, user,
                         np.random.default_rng([cfg.eval_seed, k, ci]))
        results[(name, cond)].runs.append(summarise(run))
    return list(results.values())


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

def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    _pyplot().close(fig)
    return buf.getvalue()


def plot_results(frame: pd.DataFrame, corpus: str) -> bytes:
    """Bar charts of success, turns and system accuracy per policy (both conditions) with the
    interval as error bars."""
    plt = _pyplot()
    policies = list(dict.fromkeys(frame["policy"]))
    fig, axes = plt.subplots(1, 3, figsize=(4.2 * 3, 3.8))
    width = 0.8 / len(CONDITIONS)
    x = np.arange(len(policies))
    for ax, key, label in zip(axes, ("success", "turns", "system_accuracy"),
                              ("success rate", "avg. turns", "system accuracy"), strict=True):
        for i, (cond, (_, cond_label)) in enumerate(CONDITIONS.items()):
            sub = frame[frame["condition"] == cond].set_index("policy").reindex(policies)
            mean = sub[key].to_numpy(float)
            err = np.nan_to_num((sub[f"{key}_ci_high"] - sub[f"{key}_ci_low"]).to_numpy(float) / 2)
            ax.bar(x + (i - (len(CONDITIONS) - 1) / 2) * width, mean, width, yerr=err, capsize=3,
                   label=cond_label)
        ax.set_xticks(x, policies, rotation=30, ha="right")
        ax.set_title(label)
        if key != "turns":
            ax.set_ylim(0, 1.05)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(CONDITIONS), fontsize=8, bbox_to_anchor=(0.5, -0.08))
    fig.suptitle(f"Policy evaluation on corpus {corpus} (synthetic data; 95 % intervals over runs)", fontsize=10)
    return _png(fig)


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
    plt = _pyplot()
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(10, 3.6), layout="constrained")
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
    return _png(fig)


def plot_warm_vs_cold(curves: Sequence[Curve]) -> bytes:
    """Success rate per episode of several DQN runs (with vs without the DAgger warm-up)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for i, curve in enumerate(curves):
        series = curve.series("success")
        if series is not None:
            _band(ax, series, curve.name, f"C{i}")
    ax.set_xlabel("episode")
    ax.set_ylabel("success rate")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=8)
    ax.set_title("Warm-up vs no warm-up (synthetic data; mean and range over seeds)", fontsize=10)
    return _png(fig)


# --------------------------------------------------------------------------- CLI

def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", action="append", default=[], metavar="NAME=SPEC",
                        help="a policy to evaluate (load_policy spec; {seed} = one model per training seed); "
                             "repeatable. Default: random, rule and the expert")
    parser.add_argument("--expert", required=True, type=Path, help="corpus expert JSON (the eligibility reference)")
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument("--simulator", type=Path, help="behaviour-cloned ELD folder (default: the rule user)")
    parser.add_argument("--episodes", type=int, help="episodes per run and condition (default 1000)")
    parser.add_argument("--seeds", type=int, nargs="+", help="training seeds = runs (default 0 1 2)")
    parser.add_argument("--eval-seed", type=int, help="seed of the evaluation episodes (default 0)")
    parser.add_argument("--record-episodes", type=int, help="MCAP episodes per policy (default 5; 0: none)")
    parser.add_argument("--curves", action="append", default=[], metavar="NAME=DIR",
                        help="a DAgger / DQN output folder with metrics.csv ({seed} allowed); repeatable")
    parser.add_argument("--corpus", default="unspecified", help="corpus name for the report's heading")
    parser.add_argument("--config", type=Path, help="YAML with `inventory:` and `evaluate:` sections")


def load_config(args: argparse.Namespace) -> EvalConfig:
    """The YAML `evaluate:` section with the command-line overrides applied."""
    section = load_yaml(args.config).get("evaluate") if args.config else None
    cfg = EvalConfig.from_dict(section, args.config or "<defaults>")
    overrides = {k: v for k, v in (("episodes", args.episodes), ("eval_seed", args.eval_seed),
                                   ("record_episodes", args.record_episodes),
                                   ("seeds", tuple(args.seeds) if args.seeds else None)) if v is not None}
    try:
        return dataclasses.replace(cfg, **overrides)
    except ValueError as exc:
        raise InputError("command line", str(exc)) from None


def write_outputs(folder: Path, results: Sequence[Result], cfg: EvalConfig, meta: dict[str, Any],
                  curves: Sequence[Curve]) -> pd.DataFrame:
    """results.csv / .json / .md / .png and the curve plots into `folder`."""
    frame = results_frame(results, cfg.confidence)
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


def run(args: argparse.Namespace) -> int:
    import torch

    from corpus_tools.policy.policies import CorpusExpert, load_policy

    torch.set_num_threads(1)  # Q-network inference on small batches: one thread (see ENVIRONMENT.md)
    cfg = load_config(args)
    inventory = load_corpus_config(args.config).inventory
    layout = ObservationLayout(inventory)
    expert = CorpusExpert.load(args.expert, layout)
    entries = [PolicyEntry(n, s) for n, s in parse_named(args.policy, "policy")] or [
        PolicyEntry("random", "random"), PolicyEntry("rule", "rule"), PolicyEntry("expert", f"expert:{args.expert}")]
    models = {e.name: [load_policy(e.spec_for(s), layout) for s in cfg.seeds] if e.per_seed
              else [load_policy(e.spec, layout)] for e in entries}
    curves = [load_curve(n, d, cfg.seeds) for n, d in parse_named(args.curves, "curves")]
    user, _ = load_user(args.simulator, inventory)
    out: Path = args.out
    check_output_dir(out, STAGE)
    settings = {"config": dataclasses.asdict(cfg), "policies": {e.name: e.spec for e in entries},
                "expert": str(args.expert), "simulator": str(args.simulator), "corpus": args.corpus,
                "inventory": dataclasses.asdict(inventory)}
    meta = {"corpus": args.corpus, "config_hash": config_hash(settings), "expert": str(args.expert),
            "simulator": str(args.simulator) if args.simulator else None,
            "policies": {e.name: e.spec for e in entries},
            "conditions": {k: {"noise": v[0], "label": v[1], "rates": NOISE_PRESETS[v[0]]}
                           for k, v in CONDITIONS.items()},
            "config": json.loads(json.dumps(dataclasses.asdict(cfg), default=str))}
    results = evaluate_policies(models, expert, cfg, inventory, user, progress=True)
    with staged_dir(out, STAGE) as tmp:
        frame = write_outputs(tmp, results, cfg, meta, curves)
        if cfg.record_episodes:
            record_seed = episode_seeds(cfg.eval_seed, 0, 1)[0]
            for name, policy_models in models.items():
                record_episodes(policy_models[0], tmp / "mcap" / f"{name}.mcap", episodes=cfg.record_episodes,
                                seed=record_seed, corpus=args.corpus, env_config=with_noise(cfg.env, "user-study"),
                                inventory=inventory, user=user,
                                metadata={"config_hash": meta["config_hash"], "policy": name, "noise": "user-study"})
    noisy = frame[frame["condition"] == "user-study"].set_index("policy")
    log.info("evaluate: %d policies x %d runs x %d episodes x %d conditions on corpus %s; user-study success %s -> %s",
             len(entries), len(cfg.seeds), cfg.episodes, len(CONDITIONS), args.corpus,
             {p: round(float(v), 3) for p, v in noisy["success"].items()}, out)
    return 0
