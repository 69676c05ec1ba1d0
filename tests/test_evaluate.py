"""evaluate: the Table I/II metrics, intervals, the whole stage's outputs and its bad-input handling."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from scipy import stats

from corpus_tools.cli import main
from corpus_tools.core.config import CorpusConfig
from corpus_tools.core.mcap_io import read_mcap
from corpus_tools.corpus.parse import parse_corpus
from corpus_tools.dialogue.replay import replay_corpus
from corpus_tools.env.find_task import EnvConfig
from corpus_tools.env.noise import NoiseTally, with_noise
from corpus_tools.evaluation.evaluate import (
    CONDITIONS,
    METRICS,
    Run,
    RunLog,
    episode_seeds,
    mean_ci,
    run_policies,
    run_policy,
    summarise,
)
from corpus_tools.evaluation.record import record_episodes
from corpus_tools.policy.policies import CorpusExpert, RandomPolicy, RulePolicy
from corpus_tools.policy.qnet import QNetConfig, QNetwork

torch.set_num_threads(1)
FIXTURE_RAW = Path(__file__).resolve().parents[1] / "data" / "raw" / "fixture"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
CLEAN = with_noise(EnvConfig(), "none")
NOISY = with_noise(EnvConfig(), "user-study")
SEEDS = episode_seeds(0, 0, 400)


@pytest.fixture(scope="module")
def expert() -> CorpusExpert:
    tables = parse_corpus(FIXTURE_RAW, CorpusConfig())
    return CorpusExpert.fit(replay_corpus(tables["moves"], tables["tasks"]))


# --------------------------------------------------------------------------- metrics on hand-checkable cases

def test_expert_against_itself_on_clean_input_is_fully_eligible(expert) -> None:
    m = summarise(run_policy(expert, expert, SEEDS, CLEAN))
    assert m["system_accuracy"] == 1.0 and m["im_accuracy"] == 1.0
    assert math.isnan(m["im_share_non_eligible"])  # no non-eligible response at all
    assert m["perceived_correctly"] == 1.0 and m["ssre_rate"] == m["wrong_da_rate"] == m["wrong_point_rate"] == 0.0
    assert m["moves"] == 2 * m["turns"] and m["illegal_rate"] == 0.0


def test_noise_makes_responses_non_eligible_only_through_perception(expert) -> None:
    m = summarise(run_policy(expert, expert, SEEDS, NOISY))
    # every response to a correctly perceived input is the expert's: IM accuracy 1, IM share 0
    assert m["im_accuracy"] == 1.0 and m["im_share_non_eligible"] == 0.0
    assert 0.5 < m["system_accuracy"] < 1.0
    # the injected rates are the user study's, within sampling error
    assert m["ssre_rate"] == pytest.approx(0.064, abs=0.025)
    assert m["wrong_da_rate"] == pytest.approx(0.151, abs=0.04)
    assert m["wrong_point_rate"] == pytest.approx(0.136, abs=0.05)
    assert m["perceived_correctly"] < 0.95


def test_random_policy_acts_illegally_and_does_worse(expert) -> None:
    rand = summarise(run_policy(RandomPolicy(), expert, SEEDS, CLEAN, rng=np.random.default_rng(1)))
    rule = summarise(run_policy(RulePolicy(), expert, SEEDS, CLEAN))
    assert rand["illegal_rate"] > 0.05 and rule["illegal_rate"] == 0.0
    assert rand["success"] < rule["success"] - 0.3 and rand["turns"] > rule["turns"]
    assert rand["system_accuracy"] < rule["system_accuracy"]
    assert rand["reward"] < rule["reward"]


def test_runs_are_deterministic_and_episode_seeds_disjoint(expert) -> None:
    rng = lambda: np.random.default_rng(7)  # noqa: E731
    a = summarise(run_policy(RandomPolicy(), expert, SEEDS[:100], NOISY, rng=rng()))
    b = summarise(run_policy(RandomPolicy(), expert, SEEDS[:100], NOISY, rng=rng()))
    assert a == pytest.approx(b, nan_ok=True)
    assert not set(episode_seeds(0, 0, 50)) & set(episode_seeds(0, 1, 50))
    assert not set(episode_seeds(0, 0, 50)) & set(episode_seeds(1, 0, 50))


@pytest.mark.parametrize("condition", ["user-study", "deaf", "oracle"])
def test_runs_stepped_together_log_what_they_log_alone(expert, condition) -> None:
    """run_policies (one env, a slot group per run) gives every run the RunLog run_policy gives it."""
    runs = [(RandomPolicy(), episode_seeds(0, 0, 60), 1), (RulePolicy(), episode_seeds(0, 1, 25), 2),
            (expert, episode_seeds(0, 2, 40), 3), (RandomPolicy(), episode_seeds(0, 1, 25), 4)]
    together = run_policies([Run(p, s, np.random.default_rng(r)) for p, s, r in runs], expert, NOISY,
                            condition=condition)
    for (policy, seeds, r), log in zip(runs, together, strict=True):
        alone = run_policy(policy, expert, seeds, NOISY, rng=np.random.default_rng(r), condition=condition)
        for field in ("eligible", "agree", "perceived_ok", "illegal", "actions", "success", "turns", "reward"):
            assert np.array_equal(getattr(log, field), getattr(alone, field)), field
        assert (log.errors, log.keys, log.tally) == (alone.errors, alone.keys, alone.tally)
    assert together[0].tally.speech > 0 and len(together[0].actions) > 60
    lean = run_policies([Run(p, s, np.random.default_rng(r)) for p, s, r in runs], expert, NOISY,
                        condition=condition, observation_keys=False)
    assert all(log.keys == {} and np.array_equal(log.actions, full.actions) and log.errors == full.errors
               for log, full in zip(lean, together, strict=True))


def test_recorded_episodes_are_the_evaluation_episodes(tmp_path: Path, expert) -> None:
    """Under clean perception the single-env recording replays the batched run's first episodes."""
    run = run_policy(RulePolicy(), expert, SEEDS[:5], CLEAN)
    record_episodes(RulePolicy(), tmp_path / "r.mcap", episodes=5, seed=SEEDS[0], corpus="x", env_config=CLEAN)
    df = read_mcap(tmp_path / "r.mcap")
    ends = [m for m in df.loc[df["topic"] == "/episode", "message"] if m["event"] == "end"]
    assert [e["turns"] for e in ends] == run.turns.tolist()
    assert [e["total_reward"] for e in ends] == pytest.approx(run.reward.tolist())


def test_summary_arithmetic_on_a_constructed_log() -> None:
    log = RunLog(eligible=np.array([True, False, False, True, False]),
                 agree=np.array([True, False, False, False, False]),
                 perceived_ok=np.array([True, True, False, False, False]),
                 illegal=np.array([False, True, False, False, False]),
                 actions=np.array([0, 2, 3, 5, 6]),
                 success=np.array([True, False]), turns=np.array([2, 3]), reward=np.array([1.0, -53.0]),
                 errors={"speech": 8, "da": 2, "acts": 10, "slots": 1}, keys={},
                 tally=NoiseTally(speech=10, ssre=1, wrong_da=3, pointing=4, wrong_point=1))
    m = summarise(log)
    assert m["system_accuracy"] == pytest.approx(2 / 5)
    assert m["im_accuracy"] == pytest.approx(1 / 2)  # eligible among the 2 correctly perceived
    assert m["im_share_non_eligible"] == pytest.approx(1 / 3)  # 1 of the 3 non-eligible was perceived right
    assert m["illegal_rate"] == pytest.approx(1 / 5) and m["perceived_correctly"] == pytest.approx(2 / 5)
    assert (m["turns"], m["moves"], m["success"], m["reward"]) == (2.5, 5.0, 0.5, -26.0)
    assert (m["ssre_rate"], m["wrong_da_rate"], m["wrong_point_rate"]) == pytest.approx((0.1, 3 / 9, 0.25))
    assert (m["agreement"], m["verify_rate"]) == pytest.approx((1 / 5, 2 / 5))  # actions 2, 3 verify
    assert (m["da_error_rate"], m["slot_error_rate"]) == pytest.approx((2 / 8, 1 / 10))


def test_t_interval() -> None:
    x = [0.9, 0.8, 1.0, 0.7]
    mean, low, high = mean_ci(x)
    half = stats.t.ppf(0.975, 3) * np.std(x, ddof=1) / 2
    assert mean == pytest.approx(0.85) and (low, high) == pytest.approx((0.85 - half, 0.85 + half))
    assert mean_ci([0.5, 0.5, 0.5]) == (0.5, 0.5, 0.5)
    single = mean_ci([0.3])
    assert single[0] == 0.3 and math.isnan(single[1]) and math.isnan(single[2])
    assert mean_ci([0.2, float("nan"), 0.4])[0] == pytest.approx(0.3)
    assert all(math.isnan(v) for v in mean_ci([float("nan")]))


# --------------------------------------------------------------------------- the stage

def _qnet_checkpoints(folder: Path, seeds: list[int]) -> str:
    for s in seeds:
        torch.manual_seed(s)
        QNetwork(QNetConfig(obs_dim=35, n_actions=9, hidden1=16, hidden2=8)).save(folder / f"q_s{s}")
    return str(folder / "q_s{seed}")


def _metrics_folder(folder: Path, algo: str, episodes: int, seed: int) -> Path:
    """A trainer's output folder: metrics.csv with the trainers' columns and metrics.json naming the algorithm."""
    rng = np.random.default_rng(seed)
    ep = np.arange(1, episodes + 1)
    folder.mkdir(parents=True)
    pd.DataFrame({"episode": ep, "loss": 1 / ep + 0.01 * rng.random(episodes),
                  "eval_success": np.minimum(1, ep / episodes + 0.05 * rng.random(episodes)),
                  "eval_turns": 20 - 10 * ep / episodes, "eval_reward": -20 + 15 * ep / episodes}).to_csv(
        folder / "metrics.csv", index=False)
    (folder / "metrics.json").write_text(json.dumps({"algo": algo}))
    return folder


@pytest.fixture(scope="module")
def stage(tmp_path_factory, expert) -> tuple[Path, int]:
    tmp = tmp_path_factory.mktemp("evaluate")
    expert.save(tmp / "expert.json")
    qnet = _qnet_checkpoints(tmp, [0, 1])
    _metrics_folder(tmp / "dagger", "dagger", 25, 0)
    for s in (0, 1):
        _metrics_folder(tmp / f"dqn_s{s}", "dqn", 40, s)
        _metrics_folder(tmp / f"cold_s{s}", "dqn", 40, 10 + s)
    args = ["evaluate", "--expert", str(tmp / "expert.json"), "--out", str(tmp / "out"), "--episodes", "60",
            "--seeds", "0", "1", "--record-episodes", "2", "--corpus", "fixture",
            "--policy", "random=random", "--policy", "rule=rule", "--policy", f"expert=expert:{tmp / 'expert.json'}",
            "--policy", f"qnet=qnet:{qnet}", "--curves", f"dagger={tmp / 'dagger'}",
            "--curves", f"dqn_warm={tmp / 'dqn_s{seed}'}", "--curves", f"dqn_cold={tmp / 'cold_s{seed}'}"]
    return tmp / "out", main(args)


def test_stage_writes_every_output(stage) -> None:
    out, rc = stage
    assert rc == 0
    names = {p.name for p in out.iterdir()}
    assert {"results.csv", "results.json", "results.md", "results.png", "curves_dagger.png", "curves_dqn_warm.png",
            "curves_dqn_cold.png", "warm_vs_cold.png", "mcap"} <= names
    for png in out.glob("*.png"):
        assert png.read_bytes()[:8] == PNG_MAGIC
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".out")]  # no temp folder left


def test_stage_tables(stage) -> None:
    out, _ = stage
    frame = pd.read_csv(out / "results.csv")
    ran = set(CONDITIONS) - {"end-to-end"}  # end to end needs trained perception
    assert len(frame) == 4 * len(ran) and set(frame["condition"]) == ran
    assert (frame["runs"] == 2).all()
    for m in METRICS:
        assert {m.key, f"{m.key}_ci_low", f"{m.key}_ci_high"} <= set(frame.columns)
    expert_clean = frame[(frame["policy"] == "expert") & (frame["condition"] == "clean")].iloc[0]
    assert expert_clean["system_accuracy"] == 1.0 and expert_clean["success"] > 0.9
    rand = frame[(frame["policy"] == "random") & (frame["condition"] == "user-study")].iloc[0]
    assert rand["illegal_rate"] > 0 and rand["ssre_rate"] > 0
    md = (out / "results.md").read_text()
    assert md.startswith("# Policy evaluation — corpus `fixture`") and "synthetic" in md
    assert "| Policy | Avg. #Turns | Avg. #Moves | Success Rate | System Acc. | Expert Agreement |" in md
    deaf = frame[frame["condition"] == "deaf"].set_index("policy")
    clean = frame[frame["condition"] == "clean"].set_index("policy")
    assert deaf.loc["rule", "success"] < clean.loc["rule", "success"] - 0.3  # a policy that listens loses
    table = (out / "policy_table.md").read_text()
    assert table.startswith("# Policy table") and "| O_T / L / O | perceived act |" in table
    data = json.loads((out / "results.json").read_text())
    assert data["corpus"] == "fixture" and data["policies"]["qnet"].endswith("q_s{seed}")
    first = data["results"][0]
    assert len(first["metrics"]["success"]["values"]) == 2


def test_stage_records_mcap_per_policy(stage) -> None:
    out, _ = stage
    for name in ("random", "rule", "expert", "qnet"):
        df = read_mcap(out / "mcap" / f"{name}.mcap")
        ends = [m for m in df.loc[df["topic"] == "/episode", "message"] if m["event"] == "end"]
        assert len(ends) == 2


def test_stage_bad_input(tmp_path: Path, stage, capsys) -> None:
    out, _ = stage
    expert = str(out.parent / "expert.json")
    base = ["evaluate", "--expert", expert, "--episodes", "5", "--seeds", "0", "--record-episodes", "0"]
    assert main(base + ["--out", str(tmp_path / "a"), "--policy", "x=rule", "--policy", "x=random"]) == 2
    assert "given twice" in capsys.readouterr().err
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "keep.txt").write_text("mine")
    assert main(base + ["--out", str(foreign), "--policy", "r=rule"]) == 2
    assert [p.name for p in foreign.iterdir()] == ["keep.txt"]
    assert main(base + ["--out", str(tmp_path / "b"), "--curves", f"c={tmp_path / 'missing'}"]) == 2
    assert "metrics.csv" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
