"""HEL's belief state: the rule table, the error module, and that nothing of the hidden goal
reaches the observation (a property test over whole episodes)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from corpus_tools.core.config import Inventory
from corpus_tools.core.spec import ACTION_ID, Intent, IntentCodec, Var
from corpus_tools.dialogue import belief
from corpus_tools.dialogue.belief import BeliefTracker, Dims
from corpus_tools.env.find_task import BatchedFindTaskEnv, EnvConfig, FindTaskEnv, deaf
from corpus_tools.env.noise import with_noise
from corpus_tools.policy.policies import RulePolicy

INV = Inventory()
A = ACTION_ID
U, M, X = Var.UNKNOWN, Var.MATCH, Var.MISMATCH


def tracker_after(*events: tuple) -> BeliefTracker:
    """Events: ("user", Intent) or ("hel", action name, target)."""
    t = BeliefTracker(INV)
    for ev in events:
        if ev[0] == "user":
            t.observe_user(ev[1])
        else:
            t.observe_hel(A[ev[1]], *ev[2:])
    return t


# --------------------------------------------------------------------------- the rule table

def test_unknown_until_informed_and_match_when_provided() -> None:
    t = tracker_after()
    assert t.state == (U, U, U)
    t.observe_user(Intent(da="instruct", type="cup", attribute="red"))
    assert t.state == (M, U, U) and t.hyp.type == "cup" and t.hyp.attribute == "red"
    t.observe_user(Intent(da="reply-w", point_target="drawer"))
    assert t.state == (M, M, U) and t.hyp.location == "drawer"


def test_own_search_does_not_provide_the_location() -> None:
    t = tracker_after(("user", Intent(da="instruct", type="cup")), ("hel", "search_location", "shelf"))
    assert t.state[1] == U and t.hyp.location == "shelf"
    t.observe_user(Intent(da="reply-n"))
    assert t.state[1] == X  # "not there"
    t = tracker_after(("user", Intent(da="instruct", location="drawer")), ("hel", "search_location", "drawer"))
    assert t.state[1] == M  # opening the location the user gave keeps it


def test_rejections_and_confirmations_after_verifications() -> None:
    t = tracker_after(("user", Intent(da="instruct", type="cup")), ("hel", "verify_type"))
    t.observe_user(Intent(da="reply-y"))
    assert t.state[0] == M
    no = tracker_after(("user", Intent(da="instruct", type="cup")), ("hel", "verify_type"), ("user", Intent(da="reply-n")))
    assert no.state[0] == X
    corrected = tracker_after(("user", Intent(da="instruct", type="cup")), ("hel", "verify_type"),
                              ("user", Intent(da="reply-n", type="ball")))
    assert corrected.state[0] == M and corrected.hyp.type == "ball"  # a different value is provided


def test_object_in_hand_rejected_refused_and_put_back() -> None:
    base = (("user", Intent(da="instruct", type="cup", location="drawer")), ("hel", "verify_object", "red-cup"))
    t = tracker_after(*base)
    assert t.state[2] == M and t.hyp.object == "red-cup"  # in hand, not rejected
    t.observe_user(Intent(da="reply-n"))
    assert t.state[2] == X
    t.observe_hel(A["put_back"])
    assert t.state[2] == U and t.hyp.object is None
    t = tracker_after(*base, ("user", Intent(da="clarify", attribute="blue")))
    assert t.state[2] == X  # the user describes another colour than the one shown
    t = tracker_after(*base, ("user", Intent(da="acknowledge")), ("hel", "hand_over"))
    assert t.state[2] == M and t.hyp.object == "red-cup"  # handed over: HEL cannot know it is refused
    t.observe_user(Intent(da="reply-n"))
    assert t.state[2] == X and t.hyp.object == "red-cup"  # ELD's "no" refuses it: still in hand
    t = tracker_after(*base, ("hel", "hand_over"), ("user", Intent(da="clarify", attribute="blue")))
    assert t.state[2] == X  # "the blue one": a correction refuses it too


def test_speech_wins_over_pointing_and_pointing_over_the_object_slot() -> None:
    codec, d = IntentCodec(INV), Dims.of(INV)
    codes = codec.encode_many([Intent(type="ball", object="red-cup", point_target="blue-bottle", location="shelf"),
                               Intent(object="red-cup", point_target="drawer")])
    t, a, loc = belief.provided_values(codes, d)
    assert INV.types[t[0]] == "ball" and INV.attributes[a[0]] == "blue" and INV.locations[loc[0]] == "shelf"
    assert INV.types[t[1]] == "cup" and INV.locations[loc[1]] == "drawer"


def test_error_module_flips_only_new_matches() -> None:
    before = np.array([[U, M, U], [U, U, U]])
    after = np.array([[M, M, X], [M, M, M]])
    out, flipped = belief.inject(before, after, 1.0, np.zeros((2, 3)))
    assert out.tolist() == [[X, M, X], [X, X, X]] and flipped.tolist() == [[True, False, False], [True, True, True]]
    rng = np.random.default_rng(0)
    n = 20_000
    out, flipped = belief.inject(np.zeros((n, 3), np.int64), np.ones((n, 3), np.int64), 0.25, rng.random((n, 3)))
    assert abs(flipped.mean() - 0.25) < 0.01 and (out[flipped] == X).all()


# --------------------------------------------------------------------------- the environment

def run_rule(env: BatchedFindTaskEnv, seed: int) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """(success, turns, actions per step) of RulePolicy on one batch."""
    policy, rng = RulePolicy(env.obs_layout), np.random.default_rng(0)
    obs, info = env.reset(seed=seed)
    success, actions = np.zeros(env.n, bool), []
    while env.active.any():
        a = policy.act(obs, info["action_mask"], rng)
        actions.append(a[env.active])
        obs, _, term, _, info = env.step(a)
        success |= term
    return success, info["turn"], actions


def test_observations_never_depend_on_the_hidden_goal_paired() -> None:
    """The same scene, seed, perceived acts (silence) and HEL actions, the goal moved to another
    object of the scene -> identical observations, memory block included, and masks for as long as
    both episodes run (HEL's camera sees the scene, never which object is wanted)."""
    n = 400

    def scripted(codes, rng):  # HEL hears every act as "the red cup, in the drawer" (then silence, then "no")
        out = deaf(codes, rng)
        step = scripted.calls = getattr(scripted, "calls", 0) + 1
        if step % 4 == 1:
            out.da[:], out.type[:], out.attribute[:], out.location[:] = INV.da_tags.index("instruct"), 0, 0, 0
        elif step % 4 == 3:
            out.da[:] = INV.da_tags.index("reply-n")
        return out

    a = BatchedFindTaskEnv(n, EnvConfig(), INV, perceive=scripted, autoreset=False)
    b = BatchedFindTaskEnv(n, EnvConfig(), INV, perceive=scripted, autoreset=False)
    oa, ia = a.reset(seed=0)
    scripted.calls = 0
    ob, ib = b.reset(seed=0)
    flat = b.objects.reshape(n, -1)
    other = (np.argmax(flat == b.goal_obj[:, None], axis=1) + 1 + np.arange(n) % (flat.shape[1] - 1)) % flat.shape[1]
    b.goal_obj = flat[np.arange(n), other]
    b.goal_type, b.goal_attr = b.goal_obj // len(INV.attributes), b.goal_obj % len(INV.attributes)
    b.goal_loc = other // b.config.n_objects
    assert (a.goal_obj != b.goal_obj).all() and np.array_equal(a.objects, b.objects)
    rng = np.random.default_rng(1)
    compared = differences = 0
    mem, conf = a.obs_layout.slices["memory"], a.obs_layout.slices["confidence"]
    rest = np.ones(a.obs_layout.size, bool)
    rest[conf] = False
    seen_mem = np.zeros(mem.stop - mem.start, bool)
    for _ in range(20):
        both = a.active & b.active
        differences += int((oa[both][:, rest] != ob[both][:, rest]).any(1).sum()
                           + (ia["action_mask"][both] != ib["action_mask"][both]).any(1).sum())
        # the act's confidence is drawn given whether it was perceived right (as a calibrated confidence
        # says of being right), the same draw in both: equal wherever both were right or both wrong
        right_a = np.all([c == p for c, p in zip(ia["clean"], ia["perceived"], strict=True)], axis=0)
        right_b = np.all([c == p for c, p in zip(ib["clean"], ib["perceived"], strict=True)], axis=0)
        alike = both & (right_a == right_b)
        differences += int((oa[alike][:, conf] != ob[alike][:, conf]).any(1).sum())
        compared += int(both.sum())
        act = rng.choice([A["ask_object"], A["ask_location"], A["search_location"], A["verify_object"],
                          A["hand_over"], A["put_back"]], n)
        calls = scripted.calls
        oa, _, _, _, ia = a.step(act)
        scripted.calls = calls
        ob, _, _, _, ib = b.step(act)
        seen_mem |= oa[:, mem].any(0)
    assert differences == 0 and compared > 3000
    assert seen_mem.all()  # every memory flag was set somewhere: the scene-dependent ones too


def test_paper_state_observations_never_depend_on_the_hidden_goal() -> None:
    """`state: paper` (no memory block): same perceived acts (silence) and HEL actions, different goals
    and scenes -> identical observations and masks for as long as both episodes run."""
    a = BatchedFindTaskEnv(64, EnvConfig(state="paper"), INV, perceive=deaf, autoreset=False)
    b = BatchedFindTaskEnv(64, EnvConfig(state="paper"), INV, perceive=deaf, autoreset=False)
    oa, ia = a.reset(seed=0)
    ob, ib = b.reset(seed=10_000)
    assert (a.goal_obj != b.goal_obj).any() and (a.objects != b.objects).any()
    rng = np.random.default_rng(1)
    compared = 0
    for _ in range(15):
        both = a.active & b.active
        assert np.array_equal(oa[both], ob[both]) and np.array_equal(ia["action_mask"][both], ib["action_mask"][both])
        compared += int(both.sum())
        act = rng.integers(0, 9, a.n)
        oa, _, _, _, ia = a.step(act)
        ob, _, _, _, ib = b.step(act)
    assert compared > 500


@settings(max_examples=25, deadline=None)
@given(st.lists(st.integers(0, 8), min_size=1, max_size=12), st.integers(0, 2**20), st.integers(0, 2**20))
def test_property_goal_invisible_to_belief(actions: list[int], seed_a: int, seed_b: int) -> None:
    """The belief and the mask are a function of the perceived acts and HEL's actions only: replaying
    episode A's perceived acts and actions through a fresh tracker gives A's observed states."""
    env = FindTaskEnv(EnvConfig(), INV)
    _, info = env.reset(seed=seed_a)
    t = BeliefTracker(INV)
    t.observe_user(info["perceived_intent"])
    assert tuple(int(v) for v in t.state) == info["state"]
    for a in actions:
        _, _, term, trunc, nxt = env.step(a)
        if term or trunc:
            break
        done = nxt["hel_action"]
        assert done == (A["acknowledge"] if nxt["illegal"] else a) or (a, done) == (A["verify_object"],
                                                                               A["search_location"])
        target = nxt["hel_target"]
        t.observe_hel(done, target)
        t.observe_user(nxt["perceived_intent"])
        assert tuple(int(v) for v in t.state) == nxt["state"]
        info = nxt


@pytest.mark.parametrize("hears", [False, True])
def test_wrong_hand_over_is_refused_and_costs_a_turn(hears: bool) -> None:
    """A wrong hand-over goes on (a turn, reward -1, the object still in hand); HEL learns of the
    refusal only from ELD's reaction: a "no" or a correction, never from the goal. HEL hears the
    rule user clearly while it asks; then it is deaf to ELD's reactions to the object it shows (so
    it holds wrong objects it believes right); for the hand-over it hears again, or stays deaf."""
    hearing = {"on": True}
    env = BatchedFindTaskEnv(400, EnvConfig(), INV, perceive=lambda c, rng: c if hearing["on"] else deaf(c, rng),
                             autoreset=False)
    env.reset(seed=3)
    for _ in range(4):  # ask, ask: the rule user gives type and location
        st_ = env.state
        env.step(np.where(st_[:, 0] != M, A["ask_object"], A["ask_location"]))
    hearing["on"] = False
    for _ in range(2):  # open the location, take the best match out and show it
        env.step(np.where(env.state[:, 1] == M, A["verify_object"], A["ask_location"]))
    wrong = (env.hyp[:, 3] >= 0) & (env.hyp[:, 3] != env.goal_obj) & env.active & (env.state[:, 2] == M)
    assert wrong.sum() > 50
    before_turn, held = env.turn.copy(), env.hyp[:, 3].copy()
    hearing["on"] = hears
    _, r, term, _, info = env.step(np.full(env.n, A["hand_over"]))
    assert not term[wrong].any() and (r[wrong] == -1).all() and (env.turn[wrong] == before_turn[wrong] + 1).all()
    assert (env.hyp[wrong, 3] == held[wrong]).all()
    o = info["belief_state"][:, 2]
    if not hears:  # heard nothing: HEL still believes it right (nothing read from the goal)
        assert (o[wrong] == M).all()
    else:
        said_no = info["perceived"].da == INV.da_tags.index("reply-n")
        assert (o[wrong & said_no] == X).all() and (wrong & said_no).any()
        assert (o[wrong] == X).mean() > 0.8  # the rule user says no (80 %), or names what it wants


def test_oracle_ablation_and_true_state() -> None:
    success_b, turns_b, _ = run_rule(BatchedFindTaskEnv(500, EnvConfig(), INV, autoreset=False), 5)
    env = BatchedFindTaskEnv(500, EnvConfig(state="oracle"), INV, autoreset=False)
    obs, info = env.reset(seed=5)
    assert np.array_equal(info["state"], info["true_state"])
    success_o, turns_o, _ = run_rule(env, 5)
    assert success_b.mean() > 0.8 and success_o.mean() > 0.8
    assert turns_o.mean() < turns_b.mean()  # the oracle knows which object is right before asking


def test_deaf_hel_loses_the_task() -> None:
    hearing, _, _ = run_rule(BatchedFindTaskEnv(500, EnvConfig(), INV, autoreset=False), 7)
    deaf_env = BatchedFindTaskEnv(500, EnvConfig(), INV, perceive=deaf, autoreset=False)
    success, _, _ = run_rule(deaf_env, 7)
    assert hearing.mean() - success.mean() > 0.5


def test_clean_state_equals_the_state_without_noise() -> None:
    env = BatchedFindTaskEnv(300, EnvConfig(), INV, autoreset=False)
    obs, info = env.reset(seed=2)
    assert np.array_equal(info["clean_state"], info["state"])
    noisy = BatchedFindTaskEnv(300, with_noise(EnvConfig(), "user-study"), INV, autoreset=False)
    _, info = noisy.reset(seed=2)
    differs = (info["clean_state"] != info["state"]).any(1)
    changed = np.zeros(noisy.n, bool)
    for c, p in zip(info["clean"], info["perceived"], strict=True):
        changed |= c != p
    assert not (differs & ~changed).any()  # only a misperceived act moves the belief off the clean one


def test_eld_physical_acts_are_feasible() -> None:
    env = BatchedFindTaskEnv(1000, EnvConfig(), INV, autoreset=False)
    env.reset(seed=11)
    impossible = {INV.ho_actions.index(h) for h in ("show", "hand-over", "put-back")}
    rng = np.random.default_rng(0)
    for _ in range(10):
        _, _, _, _, info = env.step(rng.integers(0, 9, env.n))
        assert not np.isin(info["clean"].ho, list(impossible)).any()


def test_single_env_is_a_batch_of_one() -> None:
    single = FindTaskEnv(with_noise(EnvConfig(error_rate=0.25), "user-study"), INV)
    batch = BatchedFindTaskEnv(1, single.config, INV, autoreset=False)
    for seed in range(20):
        o1, i1 = single.reset(seed=seed)
        o2, i2 = batch.reset(seed=[seed])
        assert np.array_equal(o1, o2[0])
        rng = np.random.default_rng(seed)
        while True:
            a = int(rng.integers(0, 9))
            o1, r1, t1, u1, i1 = single.step(a)
            o2, r2, t2, u2, i2 = batch.step(np.array([a]))
            assert np.array_equal(o1, o2[0]) and r1 == r2[0] and i1["state"] == tuple(i2["state"][0])
            if t1 or u1:
                break


@pytest.mark.parametrize("bad", ["nowhere", "Belief"])
def test_state_mode_is_checked(bad: str) -> None:
    with pytest.raises(ValueError):
        EnvConfig(state=bad)


def test_nothing_comes_out_of_a_closed_location() -> None:
    env = BatchedFindTaskEnv(300, EnvConfig(p_know=1.0), INV, autoreset=False)
    env.reset(seed=4)
    for _ in range(2):
        env.step(np.where(env.state[:, 0] != M, A["ask_object"], A["ask_location"]))
    ready = (env.state[:, 0] == M) & (env.state[:, 1] == M) & env.active
    closed = ready & ~env.opened[np.arange(env.n), np.maximum(env.hyp[:, 2], 0)]
    assert closed.sum() > 50
    _, _, _, _, info = env.step(np.full(env.n, A["verify_object"]))
    assert (info["hel_action"][closed] == A["search_location"]).all() and (info["hypotheses"][closed, 3] < 0).all()
    now_open = env.opened[np.arange(env.n), np.maximum(env.hyp[:, 2], 0)] & env.active & closed
    assert now_open.sum() > 50
    _, _, _, _, info = env.step(np.full(env.n, A["verify_object"]))
    assert (info["hel_action"][now_open] == A["verify_object"]).all()
    assert (info["hypotheses"][now_open, 3] >= 0).all()
