"""Analyse a user study like the seed's: learning effect, baseline comparison, component errors, questionnaire.

TRIALS is a CSV or Parquet table with one row per trial (columns in docs/DATA_DICTIONARY.md,
"User-study tables"). Shapiro–Wilk then a paired t-test or Wilcoxon for the learning effect;
Mann–Whitney U against a baseline (its per-subject values, or published aggregates *assumed*
uniformly distributed, as the report states); the seed's Table II error rates; Cronbach's alpha
with Feldt's interval. All statistics come from scipy.stats; docs/ARCHITECTURE.md, "study".
"""

from __future__ import annotations

import argparse
import json
import logging
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from corpus_tools.core.config import load_settings
from corpus_tools.core.errors import InputError
from corpus_tools.core.plotting import new_figure, png_bytes
from corpus_tools.core.tables import (
    atomic_write_bytes,
    atomic_write_text,
    check_output_dir,
    staged_dir,
)
from corpus_tools.evaluation.runlog import RunLog
from corpus_tools.evaluation.settings import StudyConfig

log = logging.getLogger(__name__)

TRIAL_COLUMNS = ("subject", "trial", "turns", "success", "inputs", "non_eligible")
COMPONENT_COLUMNS = ("speech_acts", "ssre", "wrong_da", "pointing_acts", "wrong_point", "perceived_ok",
                     "im_non_eligible")
QUESTIONNAIRE_COLUMNS = ("subject", "item", "construct", "score")
METRICS = ("turns", "success", "system_accuracy")
#: the most subjects a published baseline's aggregate may stand for (a study, not a population)
MAX_BASELINE_N = 10_000


# --------------------------------------------------------------------------- input tables

def read_table(path: str | Path, columns: Sequence[str], what: str) -> pd.DataFrame:
    """A CSV or Parquet table with at least `columns` (InputError otherwise)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, f"{what} table not found")
    try:
        frame = pd.read_parquet(path) if path.suffix == ".parquet" else pd.read_csv(path)
    except (ValueError, OSError, pd.errors.ParserError) as exc:
        raise InputError(path, f"not a readable {what} table ({exc.__class__.__name__})") from None
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise InputError(path, f"{what} table lacks columns {missing}")
    if frame.empty:
        raise InputError(path, f"{what} table has no rows")
    return frame


def _numeric(frame: pd.DataFrame, columns: Sequence[str], path: object) -> pd.DataFrame:
    out = frame.copy()
    for col in columns:
        values = pd.to_numeric(out[col], errors="coerce")
        bad = values.isna() | ~np.isfinite(values.astype(float))
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            raise InputError(path, f"row {row + 2}: column {col!r} value {out[col].iloc[row]!r} is not a number")
        out[col] = values.astype(float)
    return out


def check_trials(frame: pd.DataFrame, path: object) -> pd.DataFrame:
    """Trials with numeric columns, sorted by subject and trial; counts checked."""
    present = [c for c in COMPONENT_COLUMNS if c in frame.columns]
    out = _numeric(frame, [c for c in TRIAL_COLUMNS if c != "subject"] + present, path)
    out["subject"] = out["subject"].astype(str)
    twice = out.duplicated(["subject", "trial"])
    if twice.any():
        row = out[twice].iloc[0]
        raise InputError(path, f"subject {row['subject']}: trial {row['trial']:g} appears twice")
    if not out["success"].isin([0.0, 1.0]).all():
        raise InputError(path, "column 'success' must be 0/1 (or true/false)")
    if (out["non_eligible"] > out["inputs"]).any() or (out[["turns", "inputs", "non_eligible"]] < 0).any(axis=None):
        raise InputError(path, "turns, inputs, non_eligible must be >= 0 and non_eligible <= inputs")
    counts = ["trial", "inputs", "non_eligible", *present]  # numbered or counted: whole numbers
    fraction = out[counts] % 1 != 0
    if fraction.any(axis=None):
        row, col = np.argwhere(fraction.to_numpy())[0]
        raise InputError(path, f"row {row + 2}: column {counts[col]!r} value {out[counts[col]].iloc[row]:g} "
                               "is not a whole number")
    if present:
        _check_components(out, path)
    return out.sort_values(["subject", "trial"], kind="stable").reset_index(drop=True)


#: component counts that cannot exceed another: (part, whole) per trial
_PARTS = (("ssre", "speech_acts"), ("im_non_eligible", "perceived_ok"), ("im_non_eligible", "non_eligible"),
          ("wrong_point", "pointing_acts"), ("perceived_ok", "inputs"))


def _check_components(trials: pd.DataFrame, path: object) -> None:
    """The component counts of every trial are consistent: none negative, a part never above its
    whole, the wrong DAs within the speech acts that were recognised (so every rate lies in [0, 1])."""
    columns = list(COMPONENT_COLUMNS)
    if (trials[columns] < 0).any(axis=None):
        raise InputError(path, f"component counts {columns} must be >= 0")
    checks = [*_PARTS, ("wrong_da", "speech_acts - ssre")]
    for part, whole in checks:
        limit = trials["speech_acts"] - trials["ssre"] if whole == "speech_acts - ssre" else trials[whole]
        over = trials[part] > limit
        if over.any():
            row = int(np.flatnonzero(over.to_numpy())[0])
            raise InputError(path, f"row {row + 2}: {part} ({trials[part].iloc[row]:g}) exceeds {whole} "
                                   f"({limit.iloc[row]:g})")


def subject_metrics(trials: pd.DataFrame) -> pd.DataFrame:
    """Per-subject turns (mean), success (share) and system_accuracy (eligible share of responses)."""
    g = trials.groupby("subject", sort=True)
    inputs = g["inputs"].sum()
    return pd.DataFrame({"turns": g["turns"].mean(), "success": g["success"].mean(),
                         "system_accuracy": (1.0 - g["non_eligible"].sum() / inputs).where(inputs > 0)})


# --------------------------------------------------------------------------- learning effect

def rank_biserial_paired(diff: np.ndarray) -> float:
    """Matched-pairs rank-biserial correlation: (R+ - R-) / (R+ + R-) over the non-zero differences."""
    d = diff[diff != 0]
    if len(d) == 0:
        return 0.0
    ranks = stats.rankdata(np.abs(d))
    plus, minus = ranks[d > 0].sum(), ranks[d < 0].sum()
    return float((plus - minus) / (plus + minus))


def paired_test(first: np.ndarray, rest: np.ndarray, alpha: float) -> dict[str, Any]:
    """Shapiro–Wilk on rest - first, then ttest_rel (normal) or wilcoxon (not normal)."""
    diff = rest - first
    out: dict[str, Any] = {"n": len(diff), "mean_first": float(np.mean(first)), "mean_rest": float(np.mean(rest)),
                           "mean_difference": float(np.mean(diff))}
    if len(diff) < 3:
        return {**out, "test": None, "note": "fewer than 3 subjects: no test"}
    if np.all(diff == diff[0]):
        return {**out, "test": None, "note": "all differences are equal: no test"}
    shapiro = stats.shapiro(diff)
    out["shapiro_w"], out["shapiro_p"] = float(shapiro.statistic), float(shapiro.pvalue)
    if shapiro.pvalue > alpha:
        res = stats.ttest_rel(rest, first)
        sd = float(np.std(diff, ddof=1))
        return {**out, "test": "paired t-test", "statistic": float(res.statistic), "p": float(res.pvalue),
                "df": int(len(diff) - 1), "effect_size": "cohen_dz",
                "effect": float(np.mean(diff) / sd) if sd > 0 else math.nan}
    res = stats.wilcoxon(rest, first)
    return {**out, "test": "Wilcoxon signed-rank", "statistic": float(res.statistic), "p": float(res.pvalue),
            "effect_size": "rank_biserial", "effect": rank_biserial_paired(diff)}


def learning_effect(trials: pd.DataFrame, k: int, alpha: float) -> tuple[dict[str, Any], pd.DataFrame]:
    """Per metric: each subject's first k trials vs the rest (docs/ARCHITECTURE.md, "study"); also
    the per-subject values."""
    counts = trials.groupby("subject").size()
    kept = counts[counts > k].index
    order = trials.groupby("subject").cumcount()
    first = subject_metrics(trials[(order < k) & trials["subject"].isin(kept)])
    rest = subject_metrics(trials[(order >= k) & trials["subject"].isin(kept)])
    results = {}
    for m in METRICS:
        both = pd.concat([first[m], rest[m]], axis=1, keys=["first", "rest"]).dropna()
        results[m] = paired_test(both["first"].to_numpy(), both["rest"].to_numpy(), alpha)
    values = pd.concat([first.assign(phase=f"first {k}"), rest.assign(phase="rest")]).reset_index()
    return {"first_trials": k, "excluded_subjects": sorted(set(counts.index) - set(kept)), "metrics": results}, values


# --------------------------------------------------------------------------- baseline

def uniform_values(mean: float, n: int, half_width: float) -> np.ndarray:
    """n values assumed uniformly distributed on [mean - w, mean + w]: the quantiles (i + 0.5) / n."""
    return stats.uniform.ppf((np.arange(n) + 0.5) / n, loc=mean - half_width, scale=2 * half_width)


def parse_aggregate(text: str) -> tuple[str, float, int, float | None]:
    """`METRIC=MEAN:N[:HALF_WIDTH]` -> (metric, mean, n, half width or None)."""
    metric, sep, rest = text.partition("=")
    parts = rest.split(":")
    try:
        if not sep or metric not in METRICS or len(parts) not in (2, 3):
            raise ValueError
        mean, n = float(parts[0]), int(parts[1])
        width = float(parts[2]) if len(parts) == 3 else None
        if not 1 <= n <= MAX_BASELINE_N or (width is not None and not 0 <= width < math.inf) \
                or not math.isfinite(mean) or mean < 0 or (metric != "turns" and mean > 1):
            raise ValueError
    except ValueError:
        raise InputError("--baseline-aggregate", f"{text!r} is not METRIC=MEAN:N[:HALF_WIDTH] with METRIC one of "
                                                 f"{', '.join(METRICS)}, MEAN >= 0 (a rate in [0, 1]), "
                                                 f"1 <= N <= {MAX_BASELINE_N}, HALF_WIDTH >= 0") from None
    return metric, mean, n, width


def compare_baseline(ours: pd.DataFrame, baseline: dict[str, np.ndarray], assumed: dict[str, str]) -> dict[str, Any]:
    """Mann–Whitney U (two-sided) per metric, with the rank-biserial correlation 2 U / (n1 n2) - 1."""
    out = {}
    for m, theirs in baseline.items():
        mine = ours[m].dropna().to_numpy()
        res = stats.mannwhitneyu(mine, theirs, alternative="two-sided")
        out[m] = {"test": "Mann-Whitney U", "n": len(mine), "n_baseline": len(theirs),
                  "mean": float(np.mean(mine)), "mean_baseline": float(np.mean(theirs)),
                  "statistic": float(res.statistic), "p": float(res.pvalue),
                  "effect_size": "rank_biserial", "effect": float(2 * res.statistic / (len(mine) * len(theirs)) - 1),
                  "baseline_values": assumed.get(m, "per-subject values")}
    return out


def baseline_values(per_subject: pd.DataFrame, table: pd.DataFrame | None, aggregates: Sequence[str],
                    source: object) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """The baseline's per-subject values per metric (from a table, or assumed from aggregates)."""
    values: dict[str, np.ndarray] = {}
    assumed: dict[str, str] = {}
    if table is not None:
        present = [m for m in METRICS if m in table.columns]
        if not present:
            raise InputError(source, f"baseline table has none of the metric columns {list(METRICS)}")
        numeric = _numeric(table, present, source)
        values = {m: numeric[m].to_numpy() for m in present}
    for text in aggregates:
        metric, mean, n, width = parse_aggregate(text)
        if width is None:
            mine = per_subject[metric].dropna()
            width = float(mine.max() - mine.min()) / 2
        values[metric] = uniform_values(mean, n, width)
        assumed[metric] = (f"assumed: {n} values uniformly distributed on [{mean - width:.4g}, {mean + width:.4g}] "
                           f"(only the mean {mean:g} and n = {n} are known)")
    return values, assumed


# --------------------------------------------------------------------------- component errors

def _rate(num: float, den: float) -> float:
    return float(num / den) if den else math.nan


def component_errors(trials: pd.DataFrame) -> dict[str, float] | None:
    """The seed's Table II, pooled over all trials (None without the component columns)."""
    if any(c not in trials.columns for c in COMPONENT_COLUMNS):
        return None
    s = trials[list(COMPONENT_COLUMNS) + ["inputs", "non_eligible"]].sum()
    return {"ssre_rate": _rate(s["ssre"], s["speech_acts"]),
            "wrong_da_rate": _rate(s["wrong_da"], s["speech_acts"] - s["ssre"]),
            "wrong_point_rate": _rate(s["wrong_point"], s["pointing_acts"]),
            "system_accuracy": _rate(s["inputs"] - s["non_eligible"], s["inputs"]),
            "im_accuracy": _rate(s["perceived_ok"] - s["im_non_eligible"], s["perceived_ok"]),
            "im_share_non_eligible": _rate(s["im_non_eligible"], s["non_eligible"])}


# --------------------------------------------------------------------------- questionnaire

def cronbach_alpha(scores: np.ndarray) -> float:
    """Cronbach's alpha of a subjects x items matrix: k / (k - 1) * (1 - sum of item variances / total variance)."""
    k = scores.shape[1]
    total = scores.sum(axis=1).var(ddof=1)
    return float(k / (k - 1) * (1 - scores.var(axis=0, ddof=1).sum() / total))


def feldt_interval(alpha: float, n: int, k: int, confidence: float) -> tuple[float, float]:
    """Feldt's interval: 1 - (1 - alpha) F quantiles with (n - 1, (n - 1)(k - 1)) degrees of freedom."""
    g = 1 - confidence
    df1, df2 = n - 1, (n - 1) * (k - 1)
    return (float(1 - (1 - alpha) * stats.f.ppf(1 - g / 2, df1, df2)),
            float(1 - (1 - alpha) * stats.f.ppf(g / 2, df1, df2)))


def questionnaire(frame: pd.DataFrame, confidence: float, source: object) -> dict[str, Any]:
    """Per construct: Cronbach's alpha with Feldt's interval over complete answers, and item means."""
    q = _numeric(frame, ["score"], source).astype({"subject": str, "item": str, "construct": str})
    clash = q.groupby("item")["construct"].nunique()
    if (clash > 1).any():
        raise InputError(source, f"item {clash[clash > 1].index[0]!r} belongs to more than one construct")
    if q.duplicated(["subject", "item"]).any():
        row = q[q.duplicated(["subject", "item"])].iloc[0]
        raise InputError(source, f"subject {row['subject']} answered item {row['item']!r} twice")
    out = {}
    for construct, part in q.groupby("construct", sort=True):
        wide = part.pivot(index="subject", columns="item", values="score")
        complete = wide.dropna()
        entry: dict[str, Any] = {"items": {str(i): float(v) for i, v in part.groupby("item")["score"].mean().items()},
                                 "mean": float(part["score"].mean()), "n_subjects": len(complete),
                                 "n_items": wide.shape[1], "incomplete_subjects": len(wide) - len(complete)}
        if wide.shape[1] >= 2 and len(complete) >= 2 and complete.sum(axis=1).var(ddof=1) > 0:
            a = cronbach_alpha(complete.to_numpy())
            low, high = feldt_interval(a, len(complete), wide.shape[1], confidence)
            entry.update(alpha=a, alpha_low=low, alpha_high=high)
        else:
            entry.update(alpha=None, note="alpha needs >= 2 items, >= 2 complete subjects and varying totals")
        out[str(construct)] = entry
    return out


# --------------------------------------------------------------------------- simulated subjects

def trials_from_episodes(subjects: Sequence[Sequence[RunLog]]) -> pd.DataFrame:
    """The trials table of simulated subjects: `subjects[s][t]` is the evaluation log of subject s's
    trial t (one episode; `evaluate.run_policy` with one seed). Inputs are the scored responses
    (their key has held-out evidence), and the counts are over those."""
    rows = []
    for s, runs in enumerate(subjects):
        for t, run in enumerate(runs):
            if len(run.turns) != 1:
                raise ValueError(f"subject {s}, trial {t}: a trial is one episode, got {len(run.turns)}")
            scored = run.scored.astype(bool)  # responses without held-out evidence are not inputs here
            non_eligible, ok = scored & ~run.eligible.astype(bool), scored & run.perceived_ok.astype(bool)
            tally = run.tally
            rows.append({"subject": f"sim{s:03d}", "trial": t + 1, "turns": int(run.turns[0]),
                         "success": bool(run.success[0]), "inputs": int(scored.sum()),
                         "non_eligible": int(non_eligible.sum()), "speech_acts": tally.speech, "ssre": tally.ssre,
                         "wrong_da": tally.wrong_da, "pointing_acts": tally.pointing,
                         "wrong_point": tally.wrong_point, "perceived_ok": int(ok.sum()),
                         "im_non_eligible": int((non_eligible & ok).sum())})
    return pd.DataFrame(rows)


def simulate_subjects(play: Callable[[int, np.random.Generator], RunLog], n_subjects: int, n_trials: int,
                      first_seed: int) -> pd.DataFrame:
    """A simulated user study: subject s's trial t is `play(seed, rng)`, one episode with the reset
    seed first_seed + s * n_trials + t (its own user-model and perception-noise draws) and a policy
    generator of its own; the logs become the trials table (`trials_from_episodes`)."""
    return trials_from_episodes([[play(first_seed + s * n_trials + t, np.random.default_rng([first_seed, s, t]))
                                  for t in range(n_trials)] for s in range(n_subjects)])


# --------------------------------------------------------------------------- report

def _p(value: float | None) -> str:
    return "" if value is None else ("< 0.001" if value < 0.001 else f"{value:.3f}")


def _f(value: Any, digits: int = 3) -> str:
    return "" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}f}"


def report_markdown(result: dict[str, Any]) -> str:
    """study.md: one table per analysis."""
    lines = [f"# User-study analysis: {result['trials_file']}", "",
             f"{result['n_subjects']} subjects, {result['n_trials']} trials.", ""]
    le = result["learning"]
    lines += [f"## Learning effect: first {le['first_trials']} trials vs the rest", "",
              "| metric | n | mean first | mean rest | Shapiro–Wilk p | test | statistic | p | effect |",
              "|---|---|---|---|---|---|---|---|---|"]
    for m, r in le["metrics"].items():
        effect = f"{r['effect_size']} = {_f(r['effect'])}" if r.get("test") else r.get("note", "")
        lines.append(f"| {m} | {r['n']} | {_f(r['mean_first'])} | {_f(r['mean_rest'])} | {_p(r.get('shapiro_p'))} "
                     f"| {r.get('test') or ''} | {_f(r.get('statistic'))} | {_p(r.get('p'))} | {effect} |")
    if le["excluded_subjects"]:
        lines += ["", f"Left out (no trial after the first {le['first_trials']}): "
                      + ", ".join(le["excluded_subjects"])]
    if result.get("baseline"):
        lines += ["", f"## Comparison with {result['baseline_name']} (Mann–Whitney U, two-sided)", "",
                  "| metric | n | mean | n baseline | mean baseline | U | p | rank-biserial | baseline values |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for m, r in result["baseline"].items():
            lines.append(f"| {m} | {r['n']} | {_f(r['mean'])} | {r['n_baseline']} | {_f(r['mean_baseline'])} "
                         f"| {_f(r['statistic'], 1)} | {_p(r['p'])} | {_f(r['effect'])} | {r['baseline_values']} |")
    if result.get("components"):
        lines += ["", "## Component errors (pooled over all trials)", "", "| measure | value |", "|---|---|"]
        lines += [f"| {k} | {_f(None if v is None else 100 * v, 1)} % |" for k, v in result["components"].items()]
    if result.get("questionnaire"):
        pct = round(100 * result["config"]["confidence"])
        lines += ["", "## Questionnaire", "",
                  f"| construct | items | subjects | Cronbach's alpha | {pct} % CI (Feldt) | mean score |",
                  "|---|---|---|---|---|---|"]
        for c, r in result["questionnaire"].items():
            ci = f"[{_f(r['alpha_low'])}, {_f(r['alpha_high'])}]" if r.get("alpha") is not None else ""
            lines.append(f"| {c} | {r['n_items']} | {r['n_subjects']} | {_f(r.get('alpha'))} | {ci} | {_f(r['mean'])} |")
        lines += ["", "Item means: " + "; ".join(f"{i} {_f(v, 2)}" for r in result["questionnaire"].values()
                                                for i, v in r["items"].items())]
    return "\n".join(lines) + "\n"


def _json_clean(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _json_clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_clean(v) for v in x]
    if isinstance(x, float) and math.isnan(x):
        return None
    return x


def box_plots(groups: dict[str, dict[str, np.ndarray]], title: str) -> bytes:
    """One panel per metric, one box per group, as PNG (`core.plotting` style)."""
    fig = new_figure(3.2 * len(groups), 3.4)
    axes = fig.subplots(1, len(groups), squeeze=False)[0]
    for ax, (metric, data) in zip(axes, groups.items(), strict=True):
        data = {name: values for name, values in data.items() if len(values)}  # e.g. no responses at all
        if data:
            ax.boxplot(list(data.values()), tick_labels=list(data))
        ax.set_title(metric)
    fig.suptitle(title)
    return png_bytes(fig)


def analyse(trials: pd.DataFrame, cfg: StudyConfig, *, questionnaire_frame: pd.DataFrame | None = None,
            baseline_table: pd.DataFrame | None = None, aggregates: Sequence[str] = (),
            source: object = "trials", baseline_name: str = "baseline",
            baseline_source: object = "baseline",
            questionnaire_source: object = "questionnaire") -> tuple[dict[str, Any], dict[str, bytes]]:
    """Every analysis of docs/ARCHITECTURE.md, "study": (result for study.json, PNG files by name)."""
    trials = check_trials(trials, source)
    if trials.groupby("subject").size().max() <= cfg.first_trials:
        raise InputError(source, f"no subject has a trial after the first {cfg.first_trials} (first_trials): "
                                 "nothing to compare the learning phase with")
    per_subject = subject_metrics(trials)
    learning, phases = learning_effect(trials, cfg.first_trials, cfg.alpha)
    result: dict[str, Any] = {"trials_file": str(Path(str(source)).name), "n_subjects": len(per_subject),
                              "n_trials": len(trials), "config": {"first_trials": cfg.first_trials,
                                                                 "alpha": cfg.alpha, "confidence": cfg.confidence},
                              "per_subject": {m: per_subject[m].to_dict() for m in METRICS}, "learning": learning,
                              "components": component_errors(trials), "baseline_name": baseline_name}
    plots = {"learning.png": box_plots(
        {m: {p: g[m].dropna().to_numpy() for p, g in phases.groupby("phase", sort=False)} for m in METRICS},
        f"Per-subject values: first {cfg.first_trials} trials vs the rest")}
    if baseline_table is not None or aggregates:
        values, assumed = baseline_values(per_subject, baseline_table, aggregates, baseline_source)
        result["baseline"] = compare_baseline(per_subject, values, assumed)
        plots["baseline.png"] = box_plots({m: {"this study": per_subject[m].dropna().to_numpy(), baseline_name: v}
                                           for m, v in values.items()}, f"This study vs {baseline_name}")
    if questionnaire_frame is not None:
        result["questionnaire"] = questionnaire(questionnaire_frame, cfg.confidence, questionnaire_source)
        q = questionnaire_frame
        plots["questionnaire.png"] = box_plots(
            {"scores": {str(c): pd.to_numeric(g["score"]).to_numpy() for c, g in q.groupby("construct")}},
            "Questionnaire scores per construct")
    return _json_clean(result), plots


# --------------------------------------------------------------------------- CLI

def run(args: argparse.Namespace) -> int:
    cfg = load_settings(StudyConfig, args)
    trials = read_table(args.trials, TRIAL_COLUMNS, "trials")
    q = read_table(args.questionnaire, QUESTIONNAIRE_COLUMNS, "questionnaire") if args.questionnaire else None
    base = read_table(args.baseline, ("subject",), "baseline") if args.baseline else None
    out: Path = args.out
    check_output_dir(out, "study")
    result, plots = analyse(trials, cfg, questionnaire_frame=q, baseline_table=base,
                            aggregates=args.baseline_aggregate, source=args.trials, baseline_name=args.baseline_name,
                            baseline_source=args.baseline, questionnaire_source=args.questionnaire)
    with staged_dir(out, "study") as tmp:
        atomic_write_text(json.dumps(result, indent=2, sort_keys=True) + "\n", tmp / "study.json")
        atomic_write_text(report_markdown(result), tmp / "study.md")
        for name, data in plots.items():
            atomic_write_bytes(data, tmp / name)
    tests = {m: r.get("test") for m, r in result["learning"]["metrics"].items()}
    log.info("study: %d subjects, %d trials; learning-effect tests %s -> %s", result["n_subjects"],
             result["n_trials"], tests, out)
    return 0
