"""FindTaskEnv / BatchedFindTaskEnv and the user-model interface."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st

from corpus_tools import ENV_ID
from corpus_tools.core.config import Inventory
from corpus_tools.core.spec import (
    ACTION_ID,
    N_ACTIONS,
    Intent,
    IntentCodec,
    RewardConfig,
    Var,
    legal,
)
from corpus_tools.dialogue.belief import Goal
from corpus_tools.dialogue.features import (
    OBSERVATION_LAYOUT,
    USER_HEADS,
    FeatureLayout,
    ObservationLayout,
    turn_buckets,
)
from corpus_tools.env.find_task import (
    BatchedFindTaskEnv,
    EnvConfig,
    FindTaskEnv,
    action_mask,
    best_slot,
    location_tables,
    stable_argsort_rows,
)
from corpus_tools.env.noise import NoisyPerception, PerceptionNoise
from corpus_tools.env.streams import PCGStreams, seed_states
from corpus_tools.simulator.usermodel import (
    HeadTable,
    RuleUser,
    content_digest,
    inverse_cdf,
    realise_batch,
    restrict_ho,
    sample_heads,
)

A = ACTION_ID
INV = Inventory()
NOISY = EnvConfig(error_rate=0.3, ssre=0.2, wrong_da=0.2, wrong_point=0.3)


def scripted(state: tuple[int, int, int]) -> int:
    """The obvious good policy: get the type, then the location, show, fix mismatches, hand over."""
    o_t, loc, obj = state
    if o_t == Var.UNKNOWN:
        return A["ask_object"]
    if o_t == Var.MISMATCH:
        return A["verify_type"]
    if obj == Var.MATCH:
        return A["hand_over"]
    if obj == Var.MISMATCH:
        return A["put_back"]
    if loc == Var.UNKNOWN:
        return A["ask_location"]
    if loc == Var.MISMATCH:
        return A["verify_location"]
    return A["verify_object"]


def run_episode(env: FindTaskEnv, seed: int, policy, rng: np.random.Generator) -> tuple[bool, int, float]:
    obs, info = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        obs, r, term, trunc, info = env.step(policy(info, rng))
        total += r
        done = term or trunc
    return bool(term), info["turn"], total


# --------------------------------------------------------------------------- gymnasium contract

def test_check_env_and_registration():
    check_env(FindTaskEnv(NOISY), skip_render_check=True)
    env = gymnasium.make(ENV_ID)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert obs in env.observation_space and obs.shape == (OBSERVATION_LAYOUT.size,) == (47,)  # 35 + memory 8 + confidence 4
    assert info["action_mask"].dtype == np.int8


def test_deterministic_given_seed():
    def trajectory(seed):
        env = FindTaskEnv(NOISY)
        obs, info = env.reset(seed=seed)
        out = [obs]
        for a in np.random.default_rng(0).integers(0, N_ACTIONS, 15):
            obs, r, term, trunc, info = env.step(int(a))
            out += [obs, np.array([r, term, trunc])]
            if term or trunc:
                obs, info = env.reset()
                out.append(obs)
        return np.concatenate(out)

    assert np.array_equal(trajectory(11), trajectory(11))
    assert not np.array_equal(trajectory(11), trajectory(12))


def test_slots_do_not_depend_on_the_batch_size():
    """Slot i of a batch of 100 (uniforms hashed per turn) plays what a batch of 4 playing the
    same seeds plays (whole-episode uniform blocks), episode after episode."""
    big = BatchedFindTaskEnv(100, NOISY)
    small = BatchedFindTaskEnv(4, NOISY)
    rng = np.random.default_rng(0)
    big.reset(seed=list(range(100, 200)))
    small.reset(seed=list(range(100, 104)))
    for _ in range(80):
        a = rng.integers(0, N_ACTIONS, 100)
        ob, rb, tb, ub, ib = big.step(a)
        o4, r4, t4, u4, i4 = small.step(a[:4])
        assert np.array_equal(ob[:4], o4) and np.array_equal(rb[:4], r4) and np.array_equal(tb[:4], t4)
        assert np.array_equal(ub[:4], u4) and np.array_equal(ib["hypotheses"][:4], i4["hypotheses"])
        assert np.array_equal(ib["turn"][:4], i4["turn"]) and np.array_equal(ib["clean_state"][:4], i4["clean_state"])


def test_episode_keys_are_the_slot_generators_draws_in_order():
    env = BatchedFindTaskEnv(3, EnvConfig(max_turns=2))
    env.reset(seed=5)
    keys = [env.keys.copy()]
    for _ in range(70):  # two turns per episode, 71 episodes per slot
        env.step(np.full(3, A["acknowledge"]))
        env.step(np.full(3, A["acknowledge"]))
        keys.append(env.keys.copy())
    for slot in range(3):
        rng = np.random.default_rng(5 + slot)
        expected = [int(rng.integers(0, 2**63, dtype=np.int64)) for _ in keys]
        assert [int(k[slot]) for k in keys] == expected


SEEDS = [0, 1, 5, 2**32 - 1, 2**32, 2**41 + 12_345, 2**63, 2**64 - 1, 2**64 + 7, 2**100 + 3, 2**127 + 99]


def test_array_streams_are_numpys_seed_sequence_and_pcg64():
    """PCGStreams seeds and draws like np.random.Generator(PCG64(SeedSequence(seed))) (what
    gymnasium's np_random builds), key after key, for seeds of 1 to 4 words and beyond."""
    for seeds in (SEEDS, SEEDS + [2**130 + 1]):
        want = np.stack([np.random.SeedSequence(x).generate_state(4, np.uint64) for x in seeds])
        assert np.array_equal(seed_states(seeds), want)
    streams = PCGStreams(SEEDS)
    gens = [gymnasium.utils.seeding.np_random(x)[0] for x in SEEDS]
    rows = np.arange(len(SEEDS))
    for _ in range(70):
        expected = [int(g.integers(0, 2**63, dtype=np.int64)) for g in gens]
        assert streams.keys(rows).tolist() == expected
    streams = PCGStreams([None, None])  # fresh entropy: two different streams
    first = streams.keys(np.arange(2))
    assert first[0] != first[1]
    for bad in (-1, 1.5):
        with pytest.raises(gymnasium.error.Error):
            PCGStreams([bad])


def test_slot_groups_play_what_separate_envs_play():
    """Slot groups, each with its own perceive hook: every group's steps (observations,
    rewards, perceived acts, noise tallies) equal those of an env of its own with its seeds."""
    rates = {"ssre": 0.2, "wrong_da": 0.2, "wrong_point": 0.3}

    def hook() -> NoisyPerception:
        return NoisyPerception(PerceptionNoise(INV, **rates))

    seeds = [list(range(10, 17)), list(range(40, 43)), list(range(70, 75))]
    hooks = [hook() for _ in seeds]
    alone_hooks = [hook() for _ in seeds]
    grouped = BatchedFindTaskEnv(15, EnvConfig(max_turns=6), perceive=[h.batch for h in hooks],
                                 groups=[len(x) for x in seeds], autoreset=False)
    alone = [BatchedFindTaskEnv(len(x), EnvConfig(max_turns=6), perceive=h.batch, autoreset=False)
             for x, h in zip(seeds, alone_hooks, strict=True)]
    out = [grouped.reset(seed=[x for group in seeds for x in group])]
    outs = [[e.reset(seed=x)] for e, x in zip(alone, seeds, strict=True)]
    rng = np.random.default_rng(0)
    for _ in range(6):
        a = rng.integers(0, N_ACTIONS, 15)
        out.append(grouped.step(a))
        start = 0
        for e, x, o in zip(alone, seeds, outs, strict=True):
            o.append(e.step(a[start:start + len(x)]))
            start += len(x)
    start = 0
    for x, o in zip(seeds, outs, strict=True):
        rows = slice(start, start + len(x))
        start += len(x)
        for mine, theirs in zip(out, o, strict=True):
            assert np.array_equal(mine[0][rows], theirs[0])
            assert all(np.array_equal(m[rows], t) for m, t in zip(mine[-1]["perceived"], theirs[-1]["perceived"],
                                                                  strict=True))
            if len(mine) == 5:
                assert np.array_equal(mine[1][rows], theirs[1]) and np.array_equal(mine[2][rows], theirs[2])
    assert [h.tally for h in hooks] == [h.tally for h in alone_hooks]
    assert hooks[0].tally.speech > 0
    with pytest.raises(ValueError):
        BatchedFindTaskEnv(15, perceive=[h.batch for h in hooks], groups=[7, 3, 4])


def test_seeded_outcomes_equal_the_previous_implementation():
    """Success / truncation counts, summed reward and ended-episode turns of random legal play,
    as the env before the speed rework (per-turn model calls, one key draw per episode)
    produced them for the same seeds: the rework changed the cost, not the episodes. (Re-pinned
    once since, when ELD's slot pattern came to be drawn given its DA: that changed the episodes.)"""
    def summary(config: EnvConfig) -> tuple[int, int, float, int]:
        env = BatchedFindTaskEnv(300, config)
        rng = np.random.default_rng(7)
        _, info = env.reset(seed=0)
        succ = trunc = turns = 0
        total = 0.0
        for _ in range(200):
            a = np.argmax(rng.random((300, N_ACTIONS)) * info["action_mask"], axis=1)
            _, r, te, tr, info = env.step(a)
            succ, trunc, total = succ + int(te.sum()), trunc + int(tr.sum()), total + float(r.sum())
            turns += int(info["turn"][te | tr].sum())
        return succ, trunc, total, turns

    assert summary(EnvConfig()) == (1339, 2010, -57993.0, 57473)
    assert summary(EnvConfig(error_rate=0.25, ssre=0.064, wrong_da=0.151, wrong_point=0.136)) == (
        1210, 2074, -58444.0, 57509)


def test_info_state_describes_the_step_before_autoreset():
    env = BatchedFindTaskEnv(50, EnvConfig(max_turns=3))
    env.reset(seed=0)
    for _ in range(3):
        _, _, _, trunc, info = env.step(np.full(50, A["ask_object"]))
    assert trunc.all() and np.array_equal(info["state"], info["belief_state"])
    assert (info["state"][:, 0] != Var.UNKNOWN).any()  # the finished episodes' belief, not the new ones'


@given(st.tuples(st.integers(0, 2), st.integers(0, 2), st.integers(0, 2)))
def test_action_mask_equals_spec_legal(state):
    assert action_mask(state).tolist() == [int(legal(a, *state)) for a in range(N_ACTIONS)]


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.lists(st.integers(0, N_ACTIONS - 1), min_size=1, max_size=25))
def test_env_masks_follow_states(seed, actions):
    env = FindTaskEnv(NOISY)
    obs, info = env.reset(seed=seed)
    for a in actions:
        mask_before, state_before = info["action_mask"], info["state"]
        assert mask_before.tolist() == [int(legal(x, *state_before)) for x in range(N_ACTIONS)]
        assert obs[:9].reshape(3, 3).argmax(1).tolist() == list(state_before)
        obs, r, term, trunc, info = env.step(a)
        assert info["illegal"] == (not legal(a, *state_before))
        if term or trunc:
            break


# --------------------------------------------------------------------------- reward cases

def test_reward_success_illegal_and_step_cost():
    env = FindTaskEnv()
    obs, info = env.reset(seed=5)
    rewards = []
    illegal_seen = False
    while True:
        state = info["state"]
        if not illegal_seen and state[2] == Var.UNKNOWN:
            hyp, turn = info["hypotheses"], info["turn"]
            obs, r, term, trunc, info = env.step(A["hand_over"])  # nothing in hand: illegal
            assert r == -50.0 and info["illegal"] and info["turn"] == turn + 1 and not term
            assert info["hypotheses"].object == hyp.object and info["hel_target"] is None
            illegal_seen = True
            continue
        obs, r, term, trunc, info = env.step(scripted(state))
        rewards.append(r)
        if term or trunc:
            break
    assert term and info["success"] and rewards[-1] == 2.0
    assert all(r == -1.0 for r in rewards[:-1])
    assert info["clean_intent"] == Intent() and info["hypotheses"].object == info["goal"].object


def test_truncation_at_max_turns():
    env = FindTaskEnv(EnvConfig(reward=RewardConfig(max_turns=4)))
    env.reset(seed=1)
    out = [env.step(A["acknowledge"]) for _ in range(4)]
    assert [o[1] for o in out] == [-1.0, -1.0, -1.0, -2.0]
    assert [o[3] for o in out] == [False, False, False, True] and not any(o[2] for o in out)
    with pytest.raises(RuntimeError):
        env.step(A["acknowledge"])
    env2 = FindTaskEnv(EnvConfig(max_turns=2))
    env2.reset(seed=1)
    assert env2.step(A["acknowledge"])[3] is False and env2.step(A["acknowledge"])[3] is True


def test_illegal_action_changes_nothing_and_user_responds_as_to_acknowledge():
    """An illegal action costs -Z and a turn; the world and ELD react exactly as to 'okay'."""
    for seed in range(20):
        a_env, b_env = FindTaskEnv(NOISY), FindTaskEnv(NOISY)
        a_env.reset(seed=seed)
        b_env.reset(seed=seed)
        illegal_obs, r, term, trunc, info = a_env.step(A["hand_over"])  # nothing in hand yet
        ack_obs, r_ack, _, _, ack_info = b_env.step(A["acknowledge"])
        assert (r, r_ack, info["illegal"], ack_info["illegal"]) == (-50.0, -1.0, True, False)
        assert info["turn"] == 1 and not term and not trunc
        assert np.array_equal(illegal_obs, ack_obs)
        assert info["clean_intent"] == ack_info["clean_intent"]
        assert info["hypotheses"] == ack_info["hypotheses"]


# --------------------------------------------------------------------------- policies

def test_scripted_policy_succeeds_fast_and_random_does_much_worse():
    env = FindTaskEnv()
    rng = np.random.default_rng(0)
    good = [run_episode(env, s, lambda info, _: scripted(info["state"]), rng) for s in range(200)]
    rand = [run_episode(env, s, lambda info, g: int(g.integers(N_ACTIONS)), rng) for s in range(200)]
    good_success, good_turns = np.mean([g[0] for g in good]), np.mean([g[1] for g in good])
    assert good_success >= 0.95 and good_turns <= 6.0
    assert np.mean([g[0] for g in rand]) < good_success - 0.3
    assert np.mean([g[2] for g in rand]) < np.mean([g[2] for g in good]) - 50


def test_scripted_policy_copes_with_noise_and_errors():
    env = FindTaskEnv(EnvConfig(error_rate=0.25, ssre=0.064, wrong_da=0.151, wrong_point=0.136))
    rng = np.random.default_rng(1)
    res = [run_episode(env, s, lambda info, _: scripted(info["state"]), rng) for s in range(200)]
    clean = [run_episode(FindTaskEnv(), s, lambda info, _: scripted(info["state"]), rng) for s in range(200)]
    assert np.mean([r[0] for r in res]) >= 0.85
    assert np.mean([r[1] for r in res]) > np.mean([r[1] for r in clean])  # errors cost turns


# --------------------------------------------------------------------------- error injection in the env

def test_error_module_flips_the_belief_not_the_world():
    env = FindTaskEnv(EnvConfig(error_rate=1.0))
    replies = []
    for seed in range(60):
        obs, info = env.reset(seed=seed)
        if info["perceived_intent"].type is None:
            continue
        goal = info["goal"]
        assert info["state"][0] == Var.MISMATCH and "O_T" in info["injected"]
        assert info["hypotheses"].type == goal.type and info["true_state"][0] == Var.MATCH
        obs, r, term, trunc, info = env.step(A["verify_type"])
        replies.append(info["clean_intent"].da)
    clean_env = FindTaskEnv()
    for seed in range(60):
        obs, info = clean_env.reset(seed=seed)
        if info["perceived_intent"].type is not None:
            assert info["state"][0] == Var.MATCH and info["injected"] == ()
    assert len(replies) >= 30
    # ELD hears HEL verify the right type: the error is in HEL's belief only
    assert np.mean([d == "reply-y" for d in replies]) >= 0.7


def test_error_module_rate_on_shown_objects():
    env = BatchedFindTaskEnv(2000, EnvConfig(error_rate=0.25), INV, autoreset=False)
    env.reset(seed=0)
    env.step(np.full(env.n, A["ask_object"]))
    env.step(np.full(env.n, A["ask_location"]))
    env.step(np.full(env.n, A["search_location"]))  # nothing comes out of a closed location
    legal = env.state[:, 1] != Var.UNKNOWN
    _, _, _, _, info = env.step(np.full(env.n, A["verify_object"]))
    took = legal & (info["hypotheses"][:, 3] >= 0) & (info["clean_state"][:, 2] == Var.MATCH)
    assert took.sum() > 500  # applicable: the turn ends with O newly MATCH
    assert abs(info["injected"][took, 2].mean() - 0.25) < 0.04
    assert (info["state"][took & info["injected"][:, 2], 2] == Var.MISMATCH).all()


def test_batched_without_autoreset_freezes_finished_episodes():
    env = BatchedFindTaskEnv(8, EnvConfig(max_turns=3), autoreset=False)
    obs, info = env.reset(seed=0)
    dones = np.zeros(8, bool)
    for _ in range(3):
        obs, rew, term, trunc, info = env.step(np.full(8, A["acknowledge"]))
        dones |= term | trunc
    assert dones.all() and not info["active"].any()
    frozen = obs.copy()
    obs, rew, term, trunc, info = env.step(np.zeros(8, int))
    assert np.array_equal(obs, frozen) and not rew.any() and not (term | trunc).any()
    obs, info = env.reset_finished()
    assert info["active"].all() and (info["turn"] == 0).all() and not np.array_equal(obs, frozen)
    obs, info = env.reset(seed=0)
    assert info["action_mask"].shape == (8, N_ACTIONS)
    assert env.single_observation_space.shape == (47,) and obs in env.observation_space


# --------------------------------------------------------------------------- user model interface

def test_feature_layout_encodings_agree():
    layout = FeatureLayout(INV)
    assert layout.size == len(layout.names) == 35
    rng = np.random.default_rng(0)
    b = 200
    hel = rng.integers(0, N_ACTIONS + 1, b)
    provided = rng.random((b, 3)) < 0.5
    prev = rng.integers(0, len(INV.da_tags) + 1, b)
    ref = rng.integers(0, 3, b)
    turn = rng.integers(0, 25, b)
    batch = layout.encode_batch(hel, provided, prev, ref, turn)
    for i in range(b):
        single = layout.encode(None if hel[i] == N_ACTIONS else int(hel[i]), tuple(provided[i]),
                               None if prev[i] == len(INV.da_tags) else INV.da_tags[prev[i]], int(ref[i]),
                               int(turn[i]))
        assert np.array_equal(single, batch[i])
    dec = layout.decode_batch(batch)
    assert np.array_equal(dec["hel_last"], hel) and np.array_equal(dec["provided"], provided)


def test_observation_table_lookups_equal_the_block_encoding():
    """encode_batch (two table lookups) gives encode_batch_reference's and encode's vectors for
    every kind of act: silence, speech with any slots, pointing at locations and objects, H-O."""
    layout, codec = ObservationLayout(INV), IntentCodec(INV)
    rng = np.random.default_rng(5)
    b = 2000
    state = rng.integers(0, 3, (b, 3))
    da = rng.integers(-1, len(INV.da_tags), b)
    codes = codec.encode_many([Intent()] * b)._replace(
        da=da, type=np.where(rng.random(b) < 0.5, rng.integers(0, len(INV.types), b), -1),
        attribute=np.where(rng.random(b) < 0.5, rng.integers(0, len(INV.attributes), b), -1),
        location=np.where(rng.random(b) < 0.5, rng.integers(0, len(INV.locations), b), -1),
        point=rng.integers(-1, len(INV.locations) + len(INV.objects), b),
        ho=rng.integers(-1, len(INV.ho_actions), b))
    got = layout.encode_batch(state, codes)
    assert got.dtype == np.float32 and got.shape == (b, layout.size)
    assert np.array_equal(got, layout.encode_batch_reference(state, codes))
    for i, intent in enumerate(codec.decode_many(codes)[:300]):
        assert np.array_equal(got[i], layout.encode(tuple(state[i]), intent))


def test_inverse_cdf_counts_the_weights_below_each_threshold():
    """Per row and head: the number of cumulative weights <= u * the head's total, capped at the
    last category (ties, zero-weight categories and u near 1 included)."""
    rng = np.random.default_rng(6)
    sizes = np.array([13, 4, 7, 1])
    weights = rng.integers(0, 3, (500, sizes.sum())).astype(float) / 4  # many ties and zeros
    weights[:, np.cumsum(sizes) - 1] += 0.25  # every head has some mass
    cum = np.concatenate([np.cumsum(w, axis=1) for w in np.split(weights, np.cumsum(sizes)[:-1], axis=1)], axis=1)
    u = rng.random((500, len(sizes)))
    u[:7] = 1 - 2.0 ** -32
    got = inverse_cdf(cum, u, sizes)
    start = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    for i in range(500):
        for h, (a, k) in enumerate(zip(start, sizes)):
            row = cum[i, a:a + k]
            assert got[i, h] == min(int((row <= u[i, h] * row[-1]).sum()), k - 1)


def test_stable_row_sort_and_best_slot_match_numpy():
    rng = np.random.default_rng(7)
    for x in (rng.random((300, 25)), rng.integers(0, 4, (300, 25)).astype(float)):  # without / with ties
        assert np.array_equal(stable_argsort_rows(x), np.argsort(x, axis=1, kind="stable"))
    objects, shown = rng.integers(0, 25, (400, 3)), rng.random((400, 3)) < 0.4
    hyp_t, hyp_a = rng.integers(-1, 5, 400), rng.integers(-1, 5, 400)
    score = 4 * (objects // 5 == hyp_t[:, None]) + 2 * ~shown + (objects % 5 == hyp_a[:, None])
    assert np.array_equal(best_slot(objects, shown, hyp_t, hyp_a, 5), np.argmax(score, axis=1))


def test_rule_user_probabilities_and_sampling():
    user = RuleUser(INV)
    layout = user.layout
    feats = np.stack([layout.encode(h, (True, False, False), None, 0, 1) for h in range(N_ACTIONS)]
                     + [layout.encode(None, (False,) * 3, None, 0, 0)])
    p = user.probs(feats)
    assert p["da"].shape == (10, len(USER_HEADS["da"])) and p["ho"].shape == (10, len(USER_HEADS["ho"]))
    for head in ("da", "ho"):
        assert np.allclose(p[head].sum(1), 1.0)
    assert p["reference"].shape == (10, len(USER_HEADS["da"]), 32) and np.allclose(p["reference"].sum(2), 1.0)
    assert p["da"][A["ask_object"]].argmax() == INV.da_tags.index("reply-w")
    u = np.random.default_rng(1).random((10, 3))
    batch = sample_heads(p, u)
    for i in range(10):  # the same uniforms give the same samples whatever the batch size
        one = sample_heads({k: v[i:i + 1] for k, v in p.items()}, u[i:i + 1])
        row = (one["da"][0], tuple(one["slots"][0]), one["point"][0], one["ho"][0])
        assert row == (batch["da"][i], tuple(batch["slots"][i]), batch["point"][i], batch["ho"][i])


def test_head_table_samples_what_the_user_policy_gives():
    user = RuleUser(INV)
    layout = user.layout
    feasible = np.array([[True, True, True, False, False, False, False], [True] * 4 + [False] * 3])
    table = HeadTable(user, layout, feasible)
    hel, provided, prev, ref, turn = layout.contexts()
    feats = layout.encode_batch(hel, provided, prev, ref, turn)
    assert len(np.unique(feats, axis=0)) == layout.n_contexts == len(hel)  # every context once
    bits = provided @ np.array([1, 2, 4])
    assert np.array_equal(layout.context_key(hel, bits, prev, ref, turn_buckets(turn)), np.arange(len(hel)))
    rng = np.random.default_rng(3)
    key = rng.integers(0, layout.n_contexts, 500)
    opened = rng.integers(0, 2, 500)
    u = rng.random((500, 3))
    probs = dict(user.probs(feats[key]))
    probs["ho"] = restrict_ho(probs["ho"], feasible[opened])
    want, got = sample_heads(probs, u), table.sample(key, opened, u)
    for head in ("da", "slots", "point", "ho"):
        assert np.array_equal(want[head], got[head])
    assert not np.isin(got["ho"][opened == 0], [3, 4, 5, 6]).any()


def test_shared_head_tables_follow_the_users_content():
    """HeadTable.shared: one read-only table per (user content, layout, feasibility); an env on
    a shared table plays what it plays on a table of its own; a changed user gets a new table."""
    layout = FeatureLayout(INV)
    feasible = np.array([[True, True, True, False, False, False, False], [True] * 4 + [False] * 3])
    shared = HeadTable.shared(RuleUser(INV), layout, feasible)
    assert HeadTable.shared(RuleUser(INV), FeatureLayout(INV), feasible.copy()) is shared
    own = HeadTable(RuleUser(INV), layout, feasible)
    assert np.array_equal(shared.cum, own.cum) and np.array_equal(shared.reference, own.reference)
    with pytest.raises(ValueError):
        shared.cum[0, 0, 0] = 1.0  # read-only: envs cannot change each other's table

    def trajectory(env: BatchedFindTaskEnv) -> list[np.ndarray]:
        obs, _ = env.reset(seed=3)
        out, rng = [obs], np.random.default_rng(1)
        for _ in range(30):
            out.append(env.step(rng.integers(0, N_ACTIONS, 20))[0])
        return out

    cached, fresh = BatchedFindTaskEnv(20, NOISY), BatchedFindTaskEnv(20, NOISY)
    fresh.head_table = HeadTable(fresh.user, fresh.layout, fresh._ho_feasible)
    assert cached.head_table is not fresh.head_table
    assert all(np.array_equal(a, b) for a, b in zip(trajectory(cached), trajectory(fresh), strict=True))

    changed = RuleUser(INV)
    changed._da[:, :] = changed._da[:, ::-1]  # another model: the table must follow it
    other = HeadTable.shared(changed, layout, feasible)
    assert other is not shared and not np.array_equal(other.cum, shared.cum)
    assert HeadTable.shared(RuleUser(INV), layout, ~feasible | (np.arange(7) == 0)) is not shared
    assert content_digest(changed) != content_digest(RuleUser(INV))

    class Opaque(RuleUser):  # holds a function: its content cannot be compared, so no sharing
        def __init__(self) -> None:
            super().__init__(INV)
            self.hook = lambda x: x

    assert content_digest(Opaque()) is None
    assert HeadTable.shared(Opaque(), layout, feasible) is not HeadTable.shared(Opaque(), layout, feasible)


def test_location_tables_agree_with_the_sets():
    first_out, size, kth = location_tables(4)
    for mask in range(16):
        members = [i for i in range(4) if mask >> i & 1]
        outside = [i for i in range(4) if i not in members]
        assert first_out[mask] == (outside[0] if outside else -1) and size[mask] == len(members)
        assert kth[mask, :len(members)].tolist() == members


def test_rule_user_confirms_and_denies_truthfully():
    user, layout = RuleUser(INV), FeatureLayout(INV)
    match = layout.encode(A["verify_object"], (True, True, True), None, 1, 3)
    mismatch = layout.encode(A["verify_object"], (True, True, True), None, 2, 3)
    p = user.probs(np.stack([match, mismatch]))["da"]
    assert p[0].argmax() == INV.da_tags.index("reply-y") and p[1].argmax() == INV.da_tags.index("reply-n")


def realise(head: dict, goal: Goal, believed: str, rng: np.random.Generator) -> Intent:
    """One head sample realised through `realise_batch` and decoded."""
    codec = IntentCodec(INV)
    heads = {"da": np.array([head["da"]]), "slots": np.array([head["slots"]], bool), "point": np.array([head["point"]]),
             "ho": np.array([head["ho"]])}
    codes = realise_batch(heads, np.array([INV.types.index(goal.type)]), np.array([INV.attributes.index(goal.attribute)]),
                          np.array([INV.locations.index(believed)]), codec, np.array([rng.random()]))
    return codec.decode(tuple(c[0] for c in codes))


def test_realise_fills_slots_from_goal_and_belief():
    goal = Goal("red-cup", "cup", "red", "drawer")
    rng = np.random.default_rng(0)
    da = INV.da_tags.index("instruct")
    it = realise({"da": da, "slots": [True, True, True], "point": 1, "ho": 0}, goal, "shelf", rng)
    assert it == Intent("instruct", "cup", "red", "shelf", "red-cup", "shelf", None)
    silent = realise({"da": len(INV.da_tags), "slots": [True, True, True], "point": 2, "ho": 1}, goal, "shelf", rng)
    assert silent == Intent(point_target="red-cup", ho_action=INV.ho_actions[0])
    elsewhere = {realise({"da": da, "slots": [False] * 3, "point": 3, "ho": 0}, goal, "shelf", rng).point_target
                 for _ in range(50)}
    assert elsewhere == {"drawer", "cabinet"}
    codec = IntentCodec(INV)
    heads = {"da": np.array([da]), "slots": np.array([[True, False, True]]), "point": np.array([3]),
             "ho": np.array([0])}
    codes = realise_batch(heads, np.array([0]), np.array([0]), np.array([1]), codec, np.array([0.9]))
    assert codec.decode(tuple(c[0] for c in codes)) == Intent("instruct", "cup", None, "shelf", None, "cabinet")


# --------------------------------------------------------------------------- HEL's memory

@pytest.mark.parametrize("camera_miss", [0.0, 1.0])
def test_memory_block_is_what_hel_did_and_saw(camera_miss: float) -> None:
    """HEL hears "the red cup, in the drawer", opens the drawer, shows the best match and hears "no":
    the memory block says the drawer is open, whether the camera saw a red cup there that is not
    rejected (computed here from the scene), one object rejected, never asked where; a blind camera
    sees nothing."""
    from corpus_tools.dialogue.features import MEMORY_NAMES
    from corpus_tools.env.find_task import none_codes

    heard = {"act": "instruct"}

    def hook(codes, rng):
        out = none_codes(len(codes.da))
        out.da[:] = INV.da_tags.index(heard["act"])
        if heard["act"] == "instruct":
            out.type[:], out.attribute[:], out.location[:] = (INV.types.index("cup"), INV.attributes.index("red"),
                                                              INV.locations.index("drawer"))
        return out

    env = BatchedFindTaskEnv(300, EnvConfig(camera_miss=camera_miss), INV, perceive=hook, autoreset=False)
    env.reset(seed=4)
    mem = {name: i for i, name in enumerate(MEMORY_NAMES)}
    block = env.obs_layout.slices["memory"]
    heard["act"] = "acknowledge"
    obs, *_ = env.step(np.full(env.n, ACTION_ID["search_location"]))
    m = obs[:, block]
    red_cup = INV.objects.index("red-cup")
    drawer = INV.locations.index("drawer")
    there = (env.objects[:, drawer] == red_cup).any(1)
    assert (m[:, mem["mem.opened_here"]] == 1).all() and (m[:, mem["mem.all_opened"]] == 0).all()
    assert np.array_equal(m[:, mem["mem.candidate_here"]] == 1, there & (camera_miss == 0))
    assert there.any() and (~there).any() and (m[:, mem["mem.candidate_elsewhere"]] == 0).all()
    env.step(np.full(env.n, ACTION_ID["verify_object"]))  # takes the best match out
    heard["act"] = "reply-n"
    obs, *_ = env.step(np.full(env.n, ACTION_ID["verify_object"]))  # shows it again: "no"
    m = obs[:, block]
    assert (m[:, mem["mem.rejected>=1"]] == 1).all() and (m[:, mem["mem.rejected>=2"]] == 0).all()
    assert (m[:, mem["mem.candidate_here"]] == 0).all()  # the drawer's one red cup at most, now rejected
    heard["act"] = "acknowledge"
    obs, *_ = env.step(np.full(env.n, ACTION_ID["ask_location"]))
    assert (obs[:, block][:, mem["mem.asked_location>=1"]] == 1).all()
    paper = BatchedFindTaskEnv(8, EnvConfig(state="paper"), INV, perceive=hook, autoreset=False)
    obs, _ = paper.reset(seed=4)
    obs, *_ = paper.step(np.full(8, ACTION_ID["search_location"]))
    assert not obs[:, block].any()  # the seed's three variables alone


def test_confidence_bucket_says_how_likely_the_perceived_act_is_right() -> None:
    """Drawn given whether the perceived act is right, from `da_confidence`: the perceived acts of
    the lowest bucket are right far less often than those of the highest, the bucket shares follow
    the table's, and silence has no bucket (here only DAs are misperceived)."""
    env = BatchedFindTaskEnv(4000, EnvConfig(wrong_da=0.3), INV, autoreset=False)
    obs, info = env.reset(seed=2)
    bucket = env.obs_layout.confidence_bucket(obs)
    right = info["perceived"].da == info["clean"].da
    heard = info["perceived"].da >= 0
    assert (bucket[~heard] == -1).all() and (bucket[heard] >= 0).all()
    acc = [right[heard & (bucket == b)].mean() for b in range(4)]
    assert acc[0] < acc[1] < acc[3] and acc[3] - acc[0] > 0.3
    share, accuracy = np.array(EnvConfig().da_confidence).T
    right_share = share * accuracy / (share * accuracy).sum()  # P(bucket | right)
    observed = np.bincount(bucket[heard & right], minlength=4) / (heard & right).sum()
    assert np.abs(observed - right_share).max() < 0.03


def test_a_hooks_own_confidence_sets_the_bucket():
    """A perceive hook that returns `Heard` sets the observation's confidence bucket from its own
    probability (edges `CONFIDENCE_EDGES`); NaN leaves the bucket drawn from the calibration table."""
    from corpus_tools.core.spec import Heard
    from corpus_tools.dialogue.features import OBSERVATION_LAYOUT

    def buckets(p: float) -> np.ndarray:
        env = BatchedFindTaskEnv(200, perceive=lambda codes, rng: Heard(codes, np.full(len(codes.da), p)))
        obs, info = env.reset(seed=0)
        heard = info["perceived"].da >= 0
        assert heard.sum() > 100
        return OBSERVATION_LAYOUT.confidence_bucket(obs)[heard]

    for p, bucket in ((0.3, 0), (0.5, 1), (0.8, 2), (0.95, 3)):
        assert (buckets(p) == bucket).all()
    assert len(set(buckets(float("nan")).tolist())) == 4
