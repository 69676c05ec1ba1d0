"""`corpus-tools study`: test choice, statistics and p-values equal scipy called directly on the
same numbers; Cronbach's alpha equals the textbook formula; the report and plots are written;
bad input is one error line with exit 2 and nothing written."""

from __future__ import annotations

import dataclasses

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from corpus_tools.cli import main
from corpus_tools.core.tables import MARKER
from corpus_tools.env.noise import NoiseTally
from corpus_tools.evaluation.runlog import RunLog
from corpus_tools.evaluation.study import (
    StudyConfig,
    analyse,
    cronbach_alpha,
    feldt_interval,
    trials_from_episodes,
)

K = 3


def make_trials(seed: int, skewed: bool, n_subjects: int = 12, n_trials: int = 8) -> pd.DataFrame:
    """Trials with a learning effect on turns (the first K trials are longer); `skewed` makes the
    per-subject effect heavy-tailed, so Shapiro–Wilk rejects normality."""
    rng = np.random.default_rng(seed)
    rows = []
    for s in range(n_subjects):
        extra = 1.5 + rng.exponential(1.0) ** 3 * 4 if skewed else rng.normal(2.0, 0.6)
        for t in range(n_trials):
            inputs = int(rng.integers(4, 12))
            speech = inputs - int(rng.integers(0, 2))
            ssre = int(rng.binomial(speech, 0.1))
            wrong_da = int(rng.binomial(speech - ssre, 0.1))
            pointing = int(rng.integers(0, 3))
            wrong_point = int(rng.binomial(pointing, 0.2))
            perceived_ok = inputs - ssre - wrong_da - wrong_point
            non_eligible = int(rng.integers(0, inputs // 2 + 1))
            rows.append({"subject": f"s{s:02d}", "trial": t + 1,
                         "turns": float(rng.normal(6, 1) + (extra if t < K else 0.0)),
                         "success": bool(rng.random() < 0.8), "inputs": inputs, "non_eligible": non_eligible,
                         "speech_acts": speech, "ssre": ssre, "wrong_da": wrong_da, "pointing_acts": pointing,
                         "wrong_point": wrong_point, "perceived_ok": perceived_ok,
                         "im_non_eligible": min(non_eligible, perceived_ok)})
    return pd.DataFrame(rows).sample(frac=1.0, random_state=seed)  # row order must not matter


def expected_paired(trials: pd.DataFrame, metric: str) -> tuple[str, float, float]:
    """scipy on the same numbers, computed here without the module's helpers."""
    first, rest = [], []
    for _, g in trials.sort_values("trial").groupby("subject"):
        a, b = g.iloc[:K], g.iloc[K:]
        if metric == "system_accuracy":
            first.append(1 - a["non_eligible"].sum() / a["inputs"].sum())
            rest.append(1 - b["non_eligible"].sum() / b["inputs"].sum())
        else:
            first.append(a[metric].astype(float).mean())
            rest.append(b[metric].astype(float).mean())
    first, rest = np.array(first), np.array(rest)
    if stats.shapiro(rest - first).pvalue > 0.05:
        res = stats.ttest_rel(rest, first)
        return "paired t-test", res.statistic, res.pvalue
    res = stats.wilcoxon(rest, first)
    return "Wilcoxon signed-rank", res.statistic, res.pvalue


def test_learning_effect_matches_scipy_and_uses_both_tests() -> None:
    chosen = set()
    for seed, skewed in ((1, False), (2, True)):
        trials = make_trials(seed, skewed)
        result, plots = analyse(trials, StudyConfig(first_trials=K))
        for metric in ("turns", "success", "system_accuracy"):
            test, statistic, p = expected_paired(trials, metric)
            got = result["learning"]["metrics"][metric]
            assert got["test"] == test, (seed, metric)
            assert got["statistic"] == pytest.approx(statistic, rel=1e-12)
            assert got["p"] == pytest.approx(p, rel=1e-12)
            chosen.add(test)
        turns = result["learning"]["metrics"]["turns"]
        assert turns["p"] < 0.01 and turns["mean_rest"] < turns["mean_first"]  # the planted effect is found
        assert plots["learning.png"].startswith(b"\x89PNG")
    assert chosen == {"paired t-test", "Wilcoxon signed-rank"}


def test_baseline_comparison_matches_scipy() -> None:
    trials = make_trials(3, False)
    per_subject = trials.groupby("subject")["turns"].mean().to_numpy()
    rng = np.random.default_rng(9)
    baseline = pd.DataFrame({"subject": [f"b{i}" for i in range(10)], "turns": rng.normal(9, 1.5, 10)})
    result, plots = analyse(trials, StudyConfig(), baseline_table=baseline, aggregates=["success=0.6:20:0.3"])
    want = stats.mannwhitneyu(per_subject, baseline["turns"].to_numpy(), alternative="two-sided")
    got = result["baseline"]["turns"]
    assert (got["statistic"], got["p"]) == (pytest.approx(want.statistic), pytest.approx(want.pvalue))
    assert got["effect"] == pytest.approx(2 * want.statistic / (12 * 10) - 1)
    # only the mean and n known: 20 values assumed uniformly distributed on [0.3, 0.9]
    assumed = 0.3 + 0.6 * (np.arange(20) + 0.5) / 20
    success = trials.groupby("subject")["success"].mean().to_numpy()
    want = stats.mannwhitneyu(success, assumed, alternative="two-sided")
    got = result["baseline"]["success"]
    assert got["p"] == pytest.approx(want.pvalue) and got["mean_baseline"] == pytest.approx(0.6)
    assert "assumed" in got["baseline_values"] and "uniformly" in got["baseline_values"]
    assert "baseline.png" in plots


def test_component_errors_pool_all_trials() -> None:
    trials = make_trials(4, False)
    comp = analyse(trials, StudyConfig())[0]["components"]
    s = trials.sum(numeric_only=True)
    assert comp["ssre_rate"] == pytest.approx(s["ssre"] / s["speech_acts"])
    assert comp["wrong_da_rate"] == pytest.approx(s["wrong_da"] / (s["speech_acts"] - s["ssre"]))
    assert comp["wrong_point_rate"] == pytest.approx(s["wrong_point"] / s["pointing_acts"])
    assert comp["im_share_non_eligible"] == pytest.approx(s["im_non_eligible"] / s["non_eligible"])


def test_cronbach_alpha_textbook_formula_and_feldt_interval() -> None:
    # 6 respondents x 4 items (Likert 1-5)
    x = np.array([[4, 5, 4, 4], [3, 3, 2, 3], [5, 5, 5, 4], [2, 1, 2, 2], [4, 4, 3, 5], [3, 2, 3, 3]], float)
    k = x.shape[1]
    cov = np.cov(x, rowvar=False)
    mean_var, mean_cov = np.mean(np.diag(cov)), (cov.sum() - np.trace(cov)) / (k * (k - 1))
    textbook = k * mean_cov / (mean_var + (k - 1) * mean_cov)  # the standardised-covariance form
    assert cronbach_alpha(x) == pytest.approx(textbook, rel=1e-12)
    assert cronbach_alpha(np.tile(x[:, :1], (1, 3))) == pytest.approx(1.0)  # identical items
    low, high = feldt_interval(cronbach_alpha(x), 6, k, 0.95)
    assert low < cronbach_alpha(x) < high
    wide = feldt_interval(0.8, 10, 4, 0.95)
    narrow = feldt_interval(0.8, 200, 4, 0.95)
    assert wide[0] < narrow[0] < 0.8 < narrow[1] < wide[1]
    q = pd.DataFrame([{"subject": f"p{i}", "item": f"q{j}", "construct": "ease", "score": x[i, j]}
                      for i in range(6) for j in range(4)])
    got = analyse(make_trials(5, False), StudyConfig(), questionnaire_frame=q)[0]["questionnaire"]["ease"]
    assert got["alpha"] == pytest.approx(textbook) and (got["alpha_low"], got["alpha_high"]) == (low, high)
    assert got["items"]["q0"] == pytest.approx(x[:, 0].mean())


def test_trials_from_episodes() -> None:
    def log(eligible: list[bool], ok: list[bool], success: bool, turns: int, scored: list[bool] | None = None
            ) -> RunLog:
        n = len(ok)
        return RunLog(eligible=np.array(eligible), scored=np.array(scored or [True] * n), full_key=np.ones(n, bool),
                      agree=np.array(eligible), perceived_ok=np.array(ok),
                      illegal=np.zeros(n, bool), actions=np.zeros(n, np.int64), success=np.array([success]),
                      turns=np.array([turns]), reward=np.array([1.0]), wrong_handovers=np.zeros(1, np.int64),
                      repairs=(0, 0), errors={"speech": n, "da": 0, "acts": n, "slots": 0}, keys={},
                      tally=NoiseTally(speech=n, ssre=1, pointing=1))

    table = trials_from_episodes([[log([True, False, False, False], [True, True, False, True], True, 4,
                                       scored=[True, True, True, False])],
                                  [log([True], [True], False, 1), log([False, True], [False, True], True, 2)]])
    assert table["subject"].tolist() == ["sim000", "sim001", "sim001"]
    assert table["trial"].tolist() == [1, 1, 2]
    # the 4th response has no held-out evidence: it is not an input
    assert table[["inputs", "non_eligible", "perceived_ok", "im_non_eligible"]].iloc[0].tolist() == [3, 2, 2, 1]
    with pytest.raises(ValueError, match="one episode"):
        bad = log([True], [True], True, 1)
        trials_from_episodes([[dataclasses.replace(bad, success=np.array([True, True]), turns=np.array([1, 1]),
                                                   reward=np.array([0.0, 0.0]))]])


def test_cli_writes_the_report(tmp_path: Path) -> None:
    trials = tmp_path / "trials.csv"
    make_trials(6, False).to_csv(trials, index=False)
    q = tmp_path / "q.parquet"
    rng = np.random.default_rng(0)
    pd.DataFrame([{"subject": f"s{i}", "item": f"{c}{j}", "construct": c, "score": int(rng.integers(1, 6))}
                  for i in range(10) for c in ("ease", "trust") for j in range(3)]).to_parquet(q)
    out = tmp_path / "study"
    assert main(["study", str(trials), "--out", str(out), "--questionnaire", str(q),
                 "--baseline-aggregate", "turns=9.5:15", "--baseline-name", "HBATN"]) == 0
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "baseline.png", "learning.png", "questionnaire.png",
                                                     "study.json", "study.md"]
    result = json.loads((out / "study.json").read_text())
    assert result["n_subjects"] == 12 and set(result["questionnaire"]) == {"ease", "trust"}
    md = (out / "study.md").read_text()
    assert "Comparison with HBATN" in md and "Cronbach's alpha" in md and "assumed: 15 values" in md


@pytest.mark.parametrize("edit, expected", [
    (lambda f: f.drop(columns=["inputs"]), "lacks columns ['inputs']"),
    (lambda f: f.assign(turns=f["turns"].astype(object).where(f.index != 5, "many")), "'many' is not a number"),
    (lambda f: pd.concat([f, f.iloc[:1]]), "appears twice"),
    (lambda f: f.assign(success=2), "0/1"),
])
def test_bad_trials_exit_2_and_write_nothing(edit, expected: str, tmp_path: Path, capsys) -> None:
    trials = tmp_path / "trials.csv"
    edit(make_trials(7, False)).to_csv(trials, index=False)
    out = tmp_path / "study"
    assert main(["study", str(trials), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert expected in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_bad_aggregate_is_refused(tmp_path: Path, capsys) -> None:
    trials = tmp_path / "trials.csv"
    make_trials(8, False).to_csv(trials, index=False)
    assert main(["study", str(trials), "--out", str(tmp_path / "o"), "--baseline-aggregate", "turns=9.5"]) == 2
    assert "METRIC=MEAN:N" in capsys.readouterr().err


def test_evaluate_as_study_feeds_the_study_stage(tmp_path: Path, parsed_fixture: Path) -> None:
    """evaluate --as-study writes simulated subjects' trials; study analyses them end to end."""
    from corpus_tools.core.tables import read_tables
    from corpus_tools.dialogue.replay import replay_corpus
    from corpus_tools.policy.policies import CorpusExpert

    CorpusExpert.fit(replay_corpus(*read_tables(parsed_fixture))).save(tmp_path / "expert.json")
    out = tmp_path / "evaluation"
    assert main(["evaluate", "--expert", str(tmp_path / "expert.json"), "--out", str(out), "--episodes", "5",
                 "--seeds", "0", "--record-episodes", "0", "--policy", "random=random", "--policy", "rule=rule",
                 "--tables", str(parsed_fixture), "--as-study", "5", "--study-trials", "5"]) == 0
    trials = pd.read_csv(out / "trials.csv")
    assert len(trials) == 25 and trials["subject"].nunique() == 5
    # inputs: the responses whose key has held-out evidence
    assert (trials["inputs"] <= trials["turns"]).all() and trials["inputs"].sum() > 0.5 * trials["turns"].sum()
    assert trials["speech_acts"].sum() > 0
    assert trials.groupby("subject")["turns"].apply(tuple).nunique() > 1  # subjects differ
    assert main(["study", str(out / "trials.csv"), "--out", str(tmp_path / "study")]) == 0
    result = json.loads((tmp_path / "study" / "study.json").read_text())
    assert result["n_trials"] == 25 and result["components"]["ssre_rate"] > 0


def test_bad_questionnaire_and_short_subjects(tmp_path: Path, capsys) -> None:
    trials = make_trials(9, False)
    short = trials[trials["subject"] == "s00"].sort_values("trial").iloc[:K]  # only the learning phase
    trials = pd.concat([trials[trials["subject"] != "s00"], short])
    learning = analyse(trials, StudyConfig())[0]["learning"]
    assert learning["excluded_subjects"] == ["s00"] and learning["metrics"]["turns"]["n"] == 11
    path, q = tmp_path / "trials.csv", tmp_path / "q.csv"
    trials.to_csv(path, index=False)
    pd.DataFrame({"subject": ["a", "a", "b"], "item": ["q1", "q2", "q1"], "construct": ["ease", "ease", "trust"],
                  "score": [1, 2, 3]}).to_csv(q, index=False)
    assert main(["study", str(path), "--out", str(tmp_path / "o"), "--questionnaire", str(q)]) == 2
    err = capsys.readouterr().err
    assert "q.csv" in err and "more than one construct" in err and not (tmp_path / "o").exists()
