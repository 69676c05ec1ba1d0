"""HEL policies: random and rule baselines, the corpus expert's back-off, Q-network policy, specs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from corpus_tools.core.config import CorpusConfig
from corpus_tools.core.errors import InputError
from corpus_tools.core.spec import ACTION_ID, N_ACTIONS, Intent, Var
from corpus_tools.corpus.parse import parse_corpus
from corpus_tools.dialogue.features import OBSERVATION_LAYOUT
from corpus_tools.dialogue.replay import replay_corpus
from corpus_tools.env.find_task import BatchedFindTaskEnv, EnvConfig, action_mask
from corpus_tools.policy.policies import (
    EXPERT_LEVELS,
    LEGAL_BY_STATE,
    CorpusExpert,
    ExhaustivePolicy,
    ObsCodec,
    QPolicy,
    RandomPolicy,
    RulePolicy,
    evaluate_in_groups,
    evaluate_policy,
    evaluate_together,
    load_policy,
)
from corpus_tools.policy.qnet import QNetConfig, QNetwork

A = ACTION_ID
U, M, X = Var.UNKNOWN, Var.MATCH, Var.MISMATCH
FIXTURE_RAW = Path(__file__).resolve().parents[1] / "data" / "raw" / "fixture"
ENV = EnvConfig(error_rate=0.25)
CODEC = ObsCodec(OBSERVATION_LAYOUT)

torch.set_num_threads(1)


def obs(state: tuple[int, int, int], **intent: str) -> np.ndarray:
    return OBSERVATION_LAYOUT.encode(state, Intent(**intent))[None]


def replay_rows(rows: list[tuple[tuple[int, int, int], Intent, int]]) -> pd.DataFrame:
    """A minimal replay table (the columns CorpusExpert.fit reads)."""
    return pd.DataFrame({"obs": [OBSERVATION_LAYOUT.encode(s, i) for s, i, _ in rows],
                         "hel_action": [a for *_, a in rows]})


@pytest.fixture(scope="module")
def fixture_replay() -> pd.DataFrame:
    tables = parse_corpus(FIXTURE_RAW, CorpusConfig())
    return replay_corpus(tables["moves"], tables["tasks"])


# --------------------------------------------------------------------------- observation codes

def test_codec_keys_cover_the_observation_space_one_to_one():
    assert CODEC.size == 27 * 13 * 8 * 3 * 7
    f = CODEC.all_fields()
    assert np.array_equal(CODEC.key(f), np.arange(CODEC.size))
    o = obs((M, X, U), da="reply-w", type="cup", location="shelf", point_target="red-cup", ho_action="open")
    g = CODEC.fields(o)
    assert g.state.tolist() == [[M, X, U]] and g.slots.tolist() == [[True, False, True]]
    assert g.point.tolist() == [2] and CODEC.ho_actions[g.ho[0] - 1] == "open"
    assert CODEC.da_tags[g.da[0]] == "reply-w"


# --------------------------------------------------------------------------- baselines

def test_random_policy_draws_from_all_actions_and_masked_only_legal():
    rng = np.random.default_rng(0)
    o = np.repeat(obs((U, U, U)), 5000, axis=0)
    mask = np.repeat(action_mask((U, U, U))[None], 5000, axis=0)
    a = RandomPolicy().act(o, mask, rng)
    counts = np.bincount(a, minlength=N_ACTIONS)
    assert counts.min() > 400 and not mask[0, A["verify_type"]] and counts[A["verify_type"]] > 0
    legal_only = RandomPolicy(masked=True).act(o, mask, rng)
    assert mask[np.arange(5000), legal_only].all()
    assert set(np.unique(legal_only)) == set(np.flatnonzero(mask[0]))


@pytest.mark.parametrize("state, intent, expected", [
    ((U, U, U), {"da": "instruct"}, "ask_object"),
    ((X, M, U), {"da": "reply-w"}, "ask_object"),
    ((M, U, U), {"da": "reply-w", "type": "cup"}, "ask_location"),
    ((M, X, U), {"da": "reply-n"}, "search_location"),  # the location was rejected: look elsewhere
    ((M, M, U), {"da": "reply-w", "location": "shelf"}, "verify_object"),
    ((M, M, U), {"da": None, "point_target": "drawer"}, "verify_object"),
    ((M, M, U), {"da": "acknowledge"}, "verify_object"),
    ((M, M, X), {"da": "reply-n"}, "put_back"),
    ((M, M, M), {"da": "reply-y"}, "hand_over"),
])
def test_rule_policy_rules(state, intent, expected):
    assert RulePolicy().act(obs(state, **intent), None, np.random.default_rng(0))[0] == A[expected]


def test_rule_policy_is_legal_everywhere():
    f = CODEC.all_fields()
    a = RulePolicy().decide(f)
    assert LEGAL_BY_STATE[f.state_index, a].all()


def test_rule_policy_succeeds_much_more_than_random():
    env = BatchedFindTaskEnv(200, ENV, autoreset=False)
    rule = evaluate_policy(RulePolicy(), env, seed=11)
    rand = evaluate_policy(RandomPolicy(), env, seed=11)
    assert rule.success >= 0.9 and rule.illegal == 0.0
    assert rule.success - rand.success > 0.4 and rule.turns < rand.turns and rule.reward > rand.reward


def test_evaluate_together_equals_one_evaluation_per_policy(fixture_replay):
    """Four policies in one env of 4 x 60 slots meet the dialogues, and get the statistics, that
    60-slot evaluations of each give them (user-study noise, the error module on)."""
    env_cfg = EnvConfig(error_rate=0.25, ssre=0.064, wrong_da=0.151, wrong_point=0.136)
    torch.manual_seed(3)
    policies = [RulePolicy(), RandomPolicy(), QPolicy(QNetwork(QNetConfig(OBSERVATION_LAYOUT.size, N_ACTIONS))),
                CorpusExpert.fit(fixture_replay)]
    alone = [evaluate_policy(p, BatchedFindTaskEnv(60, env_cfg, autoreset=False), seed=21) for p in policies]
    together = evaluate_together(policies, BatchedFindTaskEnv(4 * 60, env_cfg, autoreset=False), seed=21)
    assert together == alone
    assert len({s.success for s in alone}) > 1  # the policies differ, so blocks were not mixed up
    with pytest.raises(ValueError, match="equal blocks"):
        evaluate_together(policies, BatchedFindTaskEnv(90, env_cfg, autoreset=False), seed=0)


def test_evaluate_in_groups_gives_the_same_statistics_however_policies_are_grouped(monkeypatch):
    import corpus_tools.policy.policies as policies_module

    policies = [RulePolicy(), RandomPolicy(), RulePolicy(), RandomPolicy(), RandomPolicy()]
    one_env = evaluate_in_groups(policies, 40, ENV, None, None, seed=4)
    monkeypatch.setattr(policies_module, "MAX_EVAL_SLOTS", 80)  # two policies to an env: 3 envs
    assert evaluate_in_groups(policies, 40, ENV, None, None, seed=4) == one_env
    assert one_env[0] == one_env[2] and one_env[1] == one_env[3] == one_env[4]  # same seeds, same dialogues


def test_evaluate_policy_needs_finite_episodes():
    with pytest.raises(ValueError):
        evaluate_policy(RulePolicy(), BatchedFindTaskEnv(2, ENV, autoreset=True), seed=0)


# --------------------------------------------------------------------------- exhaustive script

def test_exhaustive_script_reads_no_observation_and_is_legal_everywhere():
    rng = np.random.default_rng(0)
    f = CODEC.all_fields()
    masks = LEGAL_BY_STATE[f.state_index]
    script = ExhaustivePolicy()
    for last in range(N_ACTIONS + 1):  # + "none yet"
        prev = np.full(len(masks), last)
        a = script.act(rng.random((len(masks), OBSERVATION_LAYOUT.size)), masks, rng, last=prev)
        assert np.array_equal(a, script.act(np.zeros((len(masks), OBSERVATION_LAYOUT.size)), masks, rng, last=prev))
        assert masks[np.arange(len(masks)), a].all()
    held = action_mask((M, M, M))[None]  # an object in hand: hand it over, put it back once refused
    assert script.decide(held, np.array([A["verify_object"]]))[0] == A["hand_over"]
    assert script.decide(held, np.array([A["hand_over"]]))[0] == A["put_back"]
    assert script.decide(action_mask((M, U, U))[None])[0] == A["ask_location"]
    assert script.decide(action_mask((U, M, U))[None])[0] == A["ask_object"]
    assert isinstance(load_policy("exhaustive"), ExhaustivePolicy)


def test_exhaustive_script_succeeds_in_nearly_all_clean_dialogues():
    """Trying everything finds the goal; it needs HEL's own previous action, which the actor passes."""
    env = BatchedFindTaskEnv(400, EnvConfig(), autoreset=False)
    stats = evaluate_policy(ExhaustivePolicy(), env, seed=3)
    assert stats.success >= 0.97 and stats.illegal == 0.0

    class Forgetful(ExhaustivePolicy):
        reads_last_action = False  # never told that its hand-over was refused: hands it over again

    assert evaluate_policy(Forgetful(), env, seed=3).success < stats.success - 0.05


# --------------------------------------------------------------------------- corpus expert

def test_expert_backs_off_full_key_then_state_da_then_state_then_rule():
    s = (M, M, U)
    rows = ([(s, Intent(da="reply-w", location="shelf"), A["search_location"])] * 3
            + [(s, Intent(da="reply-w"), A["acknowledge"])] * 2
            + [(s, Intent(da="reply-w", type="cup"), A["verify_object"])]
            + [(s, Intent(da="instruct"), A["verify_location"])] * 5)
    ex = CorpusExpert.fit(replay_rows(rows))
    cases = [  # observation, expected action, deciding level
        (obs(s, da="reply-w", location="shelf"), "search_location", "full"),
        (obs(s, da="reply-w", point_target="shelf"), "search_location", "state_da"),  # unseen key: 3 of 6
        (obs(s, da="reply-y"), "verify_location", "state"),  # unseen DA: the state's most frequent
        (obs((M, U, U), da="reply-w"), "ask_location", "rule"),  # unseen state
    ]
    for o, action, level in cases:
        assert ex.act(o)[0] == A[action]
        assert ex.levels(o) == [level]


def test_expert_masks_illegal_corpus_choices_and_breaks_ties_low():
    s = (U, U, U)  # verify_type, verify_location, verify_object, hand_over are illegal here
    rows = ([(s, Intent(da="instruct"), A["verify_type"])] * 4 + [(s, Intent(da="instruct"), A["ask_object"])]
            + [(s, Intent(da="clarify"), A["hand_over"])] * 3
            + [(s, Intent(da="explain"), A["acknowledge"]), (s, Intent(da="explain"), A["ask_location"])])
    ex = CorpusExpert.fit(replay_rows(rows))
    assert ex.act(obs(s, da="instruct"))[0] == A["ask_object"]  # same level, the legal count wins
    # only illegal counts for this key and its (state, da): the state level decides
    assert ex.levels(obs(s, da="clarify")) == ["state"] and ex.act(obs(s, da="clarify"))[0] == A["ask_object"]
    assert ex.act(obs(s, da="explain"))[0] == A["ask_location"]  # 1-1 tie: lower id (1 < 8)
    f = CODEC.all_fields()
    assert LEGAL_BY_STATE[f.state_index, ex.table].all()


def test_eligible_sets_hold_only_counted_actions():
    """The sets are the fitted helpers' actions with at least the share of the key's counts, at the
    deciding level; the table's own decision is never added (none at the rule level)."""
    s = (M, M, U)
    rows = ([(s, Intent(da="reply-w"), A["verify_object"])] * 3 + [(s, Intent(da="reply-w"), A["acknowledge"])]
            + [(s, Intent(da="instruct"), A["ask_location"])])
    ex = CorpusExpert.fit(replay_rows(rows))

    def names(o: np.ndarray, share: float) -> list[str]:
        return [a for a in A if ex.eligible(o, share)[0, A[a]]]

    assert names(obs(s, da="reply-w"), 0.2) == ["verify_object", "acknowledge"]
    assert names(obs(s, da="reply-w"), 0.5) == ["verify_object"]
    assert names(obs(s, da="query-w"), 0.2) == ["ask_location", "verify_object", "acknowledge"]  # state level
    unseen = obs((M, U, U), da="reply-w")
    assert ex.levels(unseen) == ["rule"] and names(unseen, 0.2) == []
    scored, full = ex.evidence_at(ex.keys(np.concatenate([obs(s, da="reply-w"), obs(s, da="query-w"), unseen])))
    assert scored.tolist() == [True, True, False] and full.tolist() == [True, False, False]


def test_expert_json_round_trip_and_errors(tmp_path, fixture_replay):
    ex = CorpusExpert.fit(fixture_replay)
    path = tmp_path / "expert.json"
    ex.save(path)
    data = json.loads(path.read_text())
    assert data["n_rows"] == int((fixture_replay["hel_action"] >= 0).sum())
    assert {"state", "da", "slots", "point", "ho", "counts"} <= set(data["full"][0])
    back = CorpusExpert.load(path)
    assert np.array_equal(back.table, ex.table) and np.array_equal(back.level_table, ex.level_table)
    assert isinstance(load_policy(f"expert:{path}"), CorpusExpert)
    data["full"][0]["da"] = "shout"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match="bad expert key"):
        CorpusExpert.load(path)
    path.write_text("[]")
    with pytest.raises(InputError, match="not a corpus expert"):
        CorpusExpert.load(path)
    with pytest.raises(InputError):
        CorpusExpert.load(tmp_path / "missing.json")


def test_fixture_expert_beats_random(fixture_replay):
    ex = CorpusExpert.fit(fixture_replay)
    seen = fixture_replay[fixture_replay["hel_action"] >= 0]
    o = np.stack(seen["obs"].to_numpy())
    legal = LEGAL_BY_STATE[CODEC.fields(o).state_index, seen["hel_action"].to_numpy()]
    assert set(ex.levels(o[legal])) == {"full"}  # every legal corpus decision has its own key
    env = BatchedFindTaskEnv(200, ENV, autoreset=False)
    expert = evaluate_policy(ex, env, seed=5)
    rand = evaluate_policy(RandomPolicy(), env, seed=5)
    assert expert.success >= 0.9 and expert.illegal == 0.0
    assert expert.success - rand.success > 0.4 and expert.reward > rand.reward + 50


# --------------------------------------------------------------------------- Q-network policy

def test_qpolicy_masking_and_checkpoint_round_trip(tmp_path):
    torch.manual_seed(0)
    net = QNetwork(QNetConfig(OBSERVATION_LAYOUT.size, N_ACTIONS))
    with torch.no_grad():
        net.net[-1].bias[A["hand_over"]] = 100.0  # greedy: hand over, illegal without an object
    o = np.repeat(obs((U, U, U), da="instruct"), 3, axis=0)
    mask = np.repeat(action_mask((U, U, U))[None], 3, axis=0)
    assert (QPolicy(net).act(o, mask) == A["hand_over"]).all()
    masked = QPolicy(net, masked=True).act(o, mask)
    assert mask[np.arange(3), masked].all()
    net.save(tmp_path / "ck", extra={"policy": {"masked": True}})
    loaded = load_policy(f"qnet:{tmp_path / 'ck'}")
    assert loaded.masked and np.array_equal(loaded.act(o, mask), masked)
    assert not QPolicy.load(tmp_path / "ck", masked=False).masked
    assert load_policy(f"qnet-masked:{tmp_path / 'ck'}").masked


def test_load_policy_specs():
    assert load_policy("random").name == "random" and load_policy("random-masked").masked
    assert isinstance(load_policy("rule"), RulePolicy)
    for bad in ("greedy", "expert:", "rule:x", "qnet"):
        with pytest.raises(InputError):
            load_policy(bad)
    assert EXPERT_LEVELS[-1] == "rule"
