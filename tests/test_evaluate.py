"""evaluate: the Table I/II metrics, held-out eligible sets, intervals, the stage's outputs and bad input."""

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
from corpus_tools.core.spec import ACTION_ID, Intent, Var
from corpus_tools.corpus.parse import parse_corpus
from corpus_tools.corpus.split import session_splits, sessions_of
from corpus_tools.dialogue.features import OBSERVATION_LAYOUT
from corpus_tools.dialogue.replay import replay_corpus
from corpus_tools.env.find_task import BatchedFindTaskEnv, EnvConfig
from corpus_tools.env.noise import NoiseTally, with_noise
from corpus_tools.evaluation.evaluate import (
    CONDITIONS,
    METRICS,
    STAT_SUFFIXES,
    Reference,
    Run,
    RunLog,
    bootstrap_ci,
    episode_seeds,
    mean_ci,
    run_policies,
    run_policy,
    summarise,
    wilson_ci,
)
from corpus_tools.evaluation.record import record_episodes
from corpus_tools.policy.policies import (
    CorpusExpert,
    ExhaustivePolicy,
    RandomPolicy,
    RulePolicy,
)
from corpus_tools.policy.qnet import QNetConfig, QNetwork

torch.set_num_threads(1)
FIXTURE_RAW = Path(__file__).resolve().parents[1] / "data" / "raw" / "fixture"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
CLEAN = with_noise(EnvConfig(), "none")
NOISY = with_noise(EnvConfig(), "user-study")
SEEDS = episode_seeds(0, 0, 400)


@pytest.fixture(scope="module")
def reference() -> Reference:
    """The expert fitted on the default split's train and val sessions, the eligible sets on its test ones."""
    tables = parse_corpus(FIXTURE_RAW, CorpusConfig())
    rows = replay_corpus(tables["moves"], tables["tasks"])
    test = rows["session_id"].astype(str).isin(sessions_of(session_splits(rows["session_id"]), "test"))
    return Reference(CorpusExpert.fit(rows[~test]), CorpusExpert.fit(rows[test]))


@pytest.fixture(scope="module")
def expert(reference) -> CorpusExpert:
    return reference.expert


def replay_rows(rows: list[tuple[tuple[int, int, int], Intent, int]]) -> pd.DataFrame:
    """A minimal replay table (the columns CorpusExpert.fit reads)."""
    return pd.DataFrame({"obs": [OBSERVATION_LAYOUT.encode(s, i) for s, i, _ in rows],
                         "hel_action": [a for *_, a in rows]})


# --------------------------------------------------------------------------- eligible sets

def test_eligible_sets_come_from_the_held_out_helpers_never_from_the_scored_action() -> None:
    """Train helpers searched where test helpers asked: the expert's search is not eligible there;
    a key without held-out evidence at any level is unscored, whatever the action."""
    s, act = (Var.MATCH, Var.UNKNOWN, Var.UNKNOWN), Intent(da="instruct", type="cup")
    train = CorpusExpert.fit(replay_rows([(s, act, ACTION_ID["search_location"])] * 4))
    held = CorpusExpert.fit(replay_rows([(s, act, ACTION_ID["ask_location"])] * 3
                                        + [(s, act, ACTION_ID["search_location"])] * 1))
    ref = Reference(train, held, min_share=0.3)
    keys = train.keys(np.concatenate([OBSERVATION_LAYOUT.encode(s, act)[None]] * 2
                                     + [OBSERVATION_LAYOUT.encode((Var.UNKNOWN,) * 3, act)[None]]))
    assert train.table[keys[0]] == ACTION_ID["search_location"]
    eligible, scored, full = ref.score(keys, np.array([ACTION_ID["search_location"], ACTION_ID["ask_location"],
                                                       int(train.table[keys[2]])]))
    assert eligible.tolist() == [False, True, False]  # 1 of 4 counts < 30 %; the expert's own action unscored
    assert scored.tolist() == [True, True, False] and full.tolist() == [True, True, False]


def test_the_expert_is_not_eligible_by_construction(reference, expert) -> None:
    """On clean input the expert agrees with itself everywhere, but the held-out helpers did otherwise
    in some of its keys: system accuracy below 1 (it was 1 by construction before)."""
    m = summarise(run_policy(expert, reference, SEEDS, CLEAN))
    assert m["agreement"] == 1.0
    assert 0.5 < m["system_accuracy"] < 1.0 and m["im_accuracy"] == m["system_accuracy"]
    assert 0.5 < m["scored_share"] <= 1.0 and 0.0 < m["full_key_share"] < 1.0
    assert m["perceived_correctly"] == 1.0 and m["ssre_rate"] == m["wrong_da_rate"] == m["wrong_point_rate"] == 0.0
    assert m["moves"] == 2 * m["turns"] and m["illegal_rate"] == 0.0


def test_noise_changes_the_experts_responses_only_through_perception(reference, expert) -> None:
    log = run_policy(expert, reference, SEEDS, NOISY)
    m = summarise(log)
    # every response to a correctly perceived input is the expert's clean decision
    assert log.agree[log.perceived_ok].all() and not log.agree[~log.perceived_ok].all()
    assert 0.5 < m["system_accuracy"] < 1.0
    # the injected rates are the user study's, within sampling error
    assert m["ssre_rate"] == pytest.approx(0.064, abs=0.025)
    assert m["wrong_da_rate"] == pytest.approx(0.151, abs=0.04)
    assert m["wrong_point_rate"] == pytest.approx(0.136, abs=0.05)
    assert m["perceived_correctly"] < 0.95


def test_random_policy_acts_illegally_and_does_worse(reference) -> None:
    rand = summarise(run_policy(RandomPolicy(), reference, SEEDS, CLEAN, rng=np.random.default_rng(1)))
    rule = summarise(run_policy(RulePolicy(), reference, SEEDS, CLEAN))
    assert rand["illegal_rate"] > 0.05 and rule["illegal_rate"] == 0.0
    assert rand["success"] < rule["success"] - 0.3 and rand["turns"] > rule["turns"]
    assert rand["system_accuracy"] < rule["system_accuracy"]
    assert rand["reward"] < rule["reward"]


def test_runs_are_deterministic_and_episode_seeds_disjoint(reference) -> None:
    rng = lambda: np.random.default_rng(7)  # noqa: E731
    a = summarise(run_policy(RandomPolicy(), reference, SEEDS[:100], NOISY, rng=rng()))
    b = summarise(run_policy(RandomPolicy(), reference, SEEDS[:100], NOISY, rng=rng()))
    assert a == pytest.approx(b, nan_ok=True)
    assert not set(episode_seeds(0, 0, 50)) & set(episode_seeds(0, 1, 50))
    assert not set(episode_seeds(0, 0, 50)) & set(episode_seeds(1, 0, 50))


@pytest.mark.parametrize("condition", ["user-study", "deaf", "oracle"])
def test_runs_stepped_together_log_what_they_log_alone(reference, expert, condition) -> None:
    """run_policies (one env, a slot group per run) gives every run the RunLog run_policy gives it."""
    runs = [(RandomPolicy(), episode_seeds(0, 0, 60), 1), (RulePolicy(), episode_seeds(0, 1, 25), 2),
            (expert, episode_seeds(0, 2, 40), 3), (RandomPolicy(), episode_seeds(0, 1, 25), 4),
            (ExhaustivePolicy(), episode_seeds(0, 0, 30), 5)]
    together = run_policies([Run(p, s, np.random.default_rng(r)) for p, s, r in runs], reference, NOISY,
                            condition=condition)
    for (policy, seeds, r), log in zip(runs, together, strict=True):
        alone = run_policy(policy, reference, seeds, NOISY, rng=np.random.default_rng(r), condition=condition)
        for field in ("eligible", "scored", "full_key", "agree", "perceived_ok", "illegal", "actions", "success",
                      "turns", "reward", "wrong_handovers"):
            assert np.array_equal(getattr(log, field), getattr(alone, field)), field
        assert (log.repairs, log.errors, log.keys, log.tally) == (alone.repairs, alone.errors, alone.keys, alone.tally)
    assert together[0].tally.speech > 0 and len(together[0].actions) > 60
    lean = run_policies([Run(p, s, np.random.default_rng(r)) for p, s, r in runs], reference, NOISY,
                        condition=condition, observation_keys=False)
    assert all(log.keys == {} and np.array_equal(log.actions, full.actions) and log.errors == full.errors
               for log, full in zip(lean, together, strict=True))


def test_recorded_episodes_are_the_evaluation_episodes(tmp_path: Path, reference) -> None:
    """Under clean perception the single-env recording replays the batched run's first episodes."""
    run = run_policy(RulePolicy(), reference, SEEDS[:5], CLEAN)
    record_episodes(RulePolicy(), tmp_path / "r.mcap", episodes=5, seed=SEEDS[0], corpus="x", env_config=CLEAN)
    df = read_mcap(tmp_path / "r.mcap")
    ends = [m for m in df.loc[df["topic"] == "/episode", "message"] if m["event"] == "end"]
    assert [e["turns"] for e in ends] == run.turns.tolist()
    assert [e["total_reward"] for e in ends] == pytest.approx(run.reward.tolist())


def test_summary_arithmetic_on_a_constructed_log() -> None:
    log = RunLog(eligible=np.array([True, False, False, True, False, False]),
                 scored=np.array([True, True, True, True, True, False]),
                 full_key=np.array([True, False, True, True, False, False]),
                 agree=np.array([True, False, False, False, False, True]),
                 perceived_ok=np.array([True, True, False, False, False, True]),
                 illegal=np.array([False, True, False, False, False, False]),
                 actions=np.array([0, 2, 3, 5, 6, 8]),
                 success=np.array([True, False, True]), turns=np.array([2, 3, 1]), reward=np.array([1.0, -53.0, 2.0]),
                 wrong_handovers=np.array([0, 2, 1]), repairs=(4, 1),
                 errors={"speech": 8, "da": 2, "acts": 10, "slots": 1}, keys={},
                 tally=NoiseTally(speech=10, ssre=1, wrong_da=3, pointing=4, wrong_point=1))
    m = summarise(log)
    assert m["system_accuracy"] == pytest.approx(2 / 5)  # the unscored 6th response does not count
    assert (m["scored_share"], m["full_key_share"]) == pytest.approx((5 / 6, 3 / 5))
    assert m["im_accuracy"] == pytest.approx(1 / 2)  # eligible among the 2 correctly perceived scored ones
    assert m["im_share_non_eligible"] == pytest.approx(1 / 3)  # 1 of the 3 non-eligible was perceived right
    assert m["illegal_rate"] == pytest.approx(1 / 6) and m["perceived_correctly"] == pytest.approx(3 / 6)
    assert (m["turns"], m["moves"], m["success"], m["reward"]) == pytest.approx((2.0, 4.0, 2 / 3, -50 / 3))
    assert m["wrong_handovers"] == 1.0 and m["repair_rate"] == 0.25
    assert m["first_handover_precision"] == pytest.approx(1 / 3)  # only the first dialogue's first was the goal
    assert (m["ssre_rate"], m["wrong_da_rate"], m["wrong_point_rate"]) == pytest.approx((0.1, 3 / 9, 0.25))
    assert (m["agreement"], m["verify_rate"]) == pytest.approx((2 / 6, 2 / 6))  # actions 2, 3 verify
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


@pytest.mark.parametrize(("count", "units"), [(0, 1), (0, 30), (30, 30), (1, 1), (7, 40), (2999, 3000)])
def test_wilson_interval_lies_in_the_unit_interval(count: int, units: int) -> None:
    p, low, high = wilson_ci(count, units)
    z = stats.norm.ppf(0.975)
    centre = (p + z * z / (2 * units)) / (1 + z * z / units)
    half = z / (1 + z * z / units) * math.sqrt(p * (1 - p) / units + z * z / (4 * units * units))
    assert p == count / units and (low, high) == pytest.approx((centre - half, centre + half), abs=1e-12)
    assert 0.0 <= low <= p <= high <= 1.0
    assert (low == 0.0) == (count == 0) and (high == 1.0) == (count == units)
    assert all(math.isnan(v) for v in wilson_ci(0, 0))


def test_bootstrap_interval_of_a_count_stays_in_its_range() -> None:
    rare = np.zeros(100)
    rare[:2] = 1.0  # two wrong hand-overs in 100 dialogues: the t-interval would dip below 0
    assert mean_ci(rare)[1] < 0.0
    mean, low, high = bootstrap_ci(rare)
    assert mean == 0.02 and 0.0 <= low < mean < high <= 0.07 and bootstrap_ci(rare) == (mean, low, high)
    assert bootstrap_ci(np.zeros(50)) == (0.0, 0.0, 0.0)
    single = bootstrap_ci(np.array([3.0]))
    assert single[0] == 3.0 and math.isnan(single[1])


class Scripted:
    """Plays a fixed action list (one episode at a time)."""

    name = "scripted"

    def __init__(self, actions: list[str]) -> None:
        self.actions, self.turn = [ACTION_ID[a] for a in actions], 0

    def act(self, obs: np.ndarray, mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        self.turn += 1
        return np.full(len(obs), self.actions[self.turn - 1])


def test_dialogue_metrics_of_a_scripted_episode(reference) -> None:
    """Open the location, show a wrong object (ELD does not object), hand it over twice (both refused,
    both heard: O MISMATCH after each), put it back, ask: 2 wrong hand-overs, a first hand-over that
    missed, 2 rejections answered (by the second hand-over and by the question), 1 repair."""
    seed = episode_seeds(0, 0, 1111)[1110]  # ELD names type and location; the first object out is not the goal
    script = ["verify_object", "verify_object", "hand_over", "hand_over", "put_back", "ask_object"]
    env = BatchedFindTaskEnv(1, EnvConfig(max_turns=len(script)), autoreset=False)
    env.reset(seed=[seed])
    for a in script[:2]:
        info = env.step(np.array([ACTION_ID[a]]))[-1]
    assert info["hypotheses"][0, 3] != info["goal_obj"][0] and info["clean_state"][0, 2] == Var.MATCH
    log = run_policy(Scripted(script), reference, [seed], with_noise(EnvConfig(max_turns=len(script)), "none"))
    m = summarise(log)
    assert log.wrong_handovers.tolist() == [2] and not log.success[0] and log.turns.tolist() == [6]
    assert log.repairs == (2, 1) and m["repair_rate"] == 0.5 and m["first_handover_precision"] == 0.0


# --------------------------------------------------------------------------- the stage

def _qnet_checkpoints(folder: Path, seeds: list[int]) -> str:
    for s in seeds:
        torch.manual_seed(s)
        QNetwork(QNetConfig(obs_dim=OBSERVATION_LAYOUT.size, n_actions=9, hidden1=16, hidden2=8)).save(folder / f"q_s{s}")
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
def stage(tmp_path_factory, expert, parsed_fixture) -> tuple[Path, int]:
    tmp = tmp_path_factory.mktemp("evaluate")
    expert.save(tmp / "expert.json")
    qnet = _qnet_checkpoints(tmp, [0, 1])
    _metrics_folder(tmp / "dagger", "dagger", 25, 0)
    for s in (0, 1):
        _metrics_folder(tmp / f"dqn_s{s}", "dqn", 40, s)
        _metrics_folder(tmp / f"cold_s{s}", "dqn", 40, 10 + s)
    args = ["evaluate", "--expert", str(tmp / "expert.json"), "--out", str(tmp / "out"), "--episodes", "60",
            "--seeds", "0", "1", "--record-episodes", "2", "--corpus", "fixture", "--tables", str(parsed_fixture),
            "--policy", "random=random", "--policy", "rule=rule", "--policy", "exhaustive=exhaustive",
            "--policy", f"expert=expert:{tmp / 'expert.json'}",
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
    assert len(frame) == 5 * len(ran) and set(frame["condition"]) == ran
    assert (frame["runs"] == 2).all()
    for m in METRICS:
        assert {m.key, *(f"{m.key}_{x}" for x in STAT_SUFFIXES)} <= set(frame.columns)
        if m.percent:  # rates and their bounds never leave [0, 1]
            values = frame[[m.key, f"{m.key}_ci_low", f"{m.key}_ci_high", f"{m.key}_seed_min", f"{m.key}_seed_max"]]
            values = values.to_numpy(float).ravel()
            assert ((values >= 0.0) & (values <= 1.0) | np.isnan(values)).all(), m.key
            rated = frame[frame[m.key].notna()]
            assert (rated[f"{m.key}_ci_low"] <= rated[m.key]).all() and (rated[m.key] <= rated[f"{m.key}_ci_high"]).all()
    assert (frame["wrong_handovers_ci_low"] >= 0).all()
    expert_clean = frame[(frame["policy"] == "expert") & (frame["condition"] == "clean")].iloc[0]
    assert expert_clean["agreement"] == 1.0 and expert_clean["system_accuracy"] < 1.0 and expert_clean["success"] > 0.9
    exhaustive = frame[(frame["policy"] == "exhaustive") & (frame["condition"] == "clean")].iloc[0]
    assert exhaustive["success"] > 0.9 and exhaustive["wrong_handovers"] > 0 and exhaustive["illegal_rate"] == 0
    rand = frame[(frame["policy"] == "random") & (frame["condition"] == "user-study")].iloc[0]
    assert rand["illegal_rate"] > 0 and rand["ssre_rate"] > 0
    md = (out / "results.md").read_text()
    assert md.startswith("# Policy evaluation — corpus `fixture`") and "synthetic" in md
    assert "| Policy | Avg. #Turns | Avg. #Moves | Success Rate | Wrong Hand-overs / Dialogue |" in md
    assert "| Policy | System Acc. | IM Acc. | IM Contribution to Non-elig. Responses | Expert Agreement |" in md
    deaf = frame[frame["condition"] == "deaf"].set_index("policy")
    clean = frame[frame["condition"] == "clean"].set_index("policy")
    assert deaf.loc["rule", "success"] < clean.loc["rule", "success"] - 0.3  # a policy that listens loses
    table = (out / "policy_table.md").read_text()
    assert table.startswith("# Policy table") and "| O_T / L / O | perceived act |" in table
    data = json.loads((out / "results.json").read_text())
    assert data["corpus"] == "fixture" and data["policies"]["qnet"].endswith("q_s{seed}")
    first = data["results"][0]
    assert len(first["metrics"]["success"]["values"]) == 2 and data["eligible_sets"]["sessions"] == "test"


def test_stage_records_mcap_per_policy(stage) -> None:
    out, _ = stage
    for name in ("random", "rule", "exhaustive", "expert", "qnet"):
        df = read_mcap(out / "mcap" / f"{name}.mcap")
        ends = [m for m in df.loc[df["topic"] == "/episode", "message"] if m["event"] == "end"]
        assert len(ends) == 2


def test_stage_bad_input(tmp_path: Path, stage, parsed_fixture, capsys) -> None:
    out, _ = stage
    expert = str(out.parent / "expert.json")
    without_tables = ["evaluate", "--expert", expert, "--episodes", "5", "--seeds", "0", "--record-episodes", "0"]
    base = without_tables + ["--tables", str(parsed_fixture)]
    assert main(base + ["--out", str(tmp_path / "a"), "--policy", "x=rule", "--policy", "x=random"]) == 2
    assert "given twice" in capsys.readouterr().err
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "keep.txt").write_text("mine")
    assert main(base + ["--out", str(foreign), "--policy", "r=rule"]) == 2
    assert [p.name for p in foreign.iterdir()] == ["keep.txt"]
    assert main(base + ["--out", str(tmp_path / "b"), "--curves", f"c={tmp_path / 'missing'}"]) == 2
    assert "metrics.csv" in capsys.readouterr().err
    assert main(without_tables + ["--out", str(tmp_path / "c"), "--policy", "r=rule"]) == 2
    assert "--tables" in capsys.readouterr().err  # the eligible sets need the held-out sessions
    assert not any((tmp_path / x).exists() for x in "abc")
