"""The Find-task environment: HEL (the agent) helps a simulated ELD find an object.

`BatchedFindTaskEnv` steps n episodes at once in numpy; `FindTaskEnv` is the `gymnasium.Env` (id
``corpus_tools/FindTask-v0``) and is a batch of one, so the rules exist once (`dialogue.belief`,
`spec.legal`, `spec.reward`). One step is one turn: HEL acts, ELD responds, the response passes
perception and HEL's belief integrates it. The observation never depends on the hidden goal, and
results do not depend on the batch size. The world, HEL's targets and the randomness:
docs/ARCHITECTURE.md, "env".
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from itertools import pairwise
from pathlib import Path

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

from corpus_tools import ENV_ID  # noqa: F401  (registered on package import; re-exported)
from corpus_tools.core.config import Inventory
from corpus_tools.core.spec import (
    N_ACTIONS,
    Heard,
    Intent,
    IntentCodec,
    IntentCodes,
    confidence_buckets,
    legal,
    reward,
)
from corpus_tools.dialogue import belief as rules
from corpus_tools.dialogue.belief import (
    ACKNOWLEDGE,
    ASK_LOCATION,
    HAND_OVER,
    PUT_BACK,
    REF_NONE,
    SEARCH_LOCATION,
    VERIFY_LOCATION,
    VERIFY_OBJECT,
    VERIFY_TYPE,
    Dims,
    Goal,
    Hypotheses,
    Scene,
    state_keys,
)
from corpus_tools.dialogue.features import (
    HEL_NONE,
    FeatureLayout,
    ObservationLayout,
    turn_buckets,
)
from corpus_tools.env.config import EnvConfig
from corpus_tools.env.noise import PerceptionNoise
from corpus_tools.env.streams import PCGStreams
from corpus_tools.simulator.load import load_user
from corpus_tools.simulator.usermodel import (
    HeadTable,
    RuleUser,
    UserPolicy,
    realise_batch,
)


# Uniform columns per turn (stream = turn index after HEL's action + 1; the opening act uses stream 1).
U_BELIEF, U_BELIEF_CHOICE = 0, 1
U_HEADS = slice(2, 5)
U_ELSEWHERE = 5
U_NOISE = slice(6, 18)
U_INJECT = slice(18, 21)
U_CAMERA = 21
U_CONFIDENCE = 22
N_UNIFORMS = 23
# Scene columns (stream 0): goal type, attribute, location, knows?, guess, goal slot, then one per object.
N_SCENE_FIXED = 6
#: ELD's H-O acts that need nothing in its hand: always / once a location is open.
ELD_HO_ALWAYS = ("open", "close")
ELD_HO_OPENED = ("take-out",)
#: Up to this many slots the uniforms of a whole episode are hashed when it starts (one call per
#: episode instead of one per turn); above it per turn (no hashing of turns never played).
EPISODE_BLOCK_MAX_N = 64
#: What a HEL action refers to (`hel_target`): nothing, a type, a location or an object.
REFERS_NONE, REFERS_TYPE, REFERS_LOCATION, REFERS_OBJECT = 0, 1, 2, 3
REFERENT_KIND = np.full(N_ACTIONS, REFERS_NONE)
REFERENT_KIND[VERIFY_TYPE] = REFERS_TYPE
REFERENT_KIND[[VERIFY_LOCATION, SEARCH_LOCATION]] = REFERS_LOCATION
REFERENT_KIND[[VERIFY_OBJECT, HAND_OVER, PUT_BACK]] = REFERS_OBJECT


#: legal(action, O_T, L, O) as a lookup table [action, o_t, l, o].
LEGAL = np.array([[[[legal(a, ot, lo, ob) for ob in range(3)] for lo in range(3)] for ot in range(3)]
                  for a in range(N_ACTIONS)])
#: LEGAL as [action, state key] (`state_keys`).
LEGAL_BY_KEY = LEGAL.reshape(N_ACTIONS, 27)
_MASK_TABLE = LEGAL_BY_KEY.T.astype(np.int8).copy()
_LEGAL_FLAT = LEGAL_BY_KEY.ravel()  # [action * 27 + state key]


def action_masks(state: np.ndarray) -> np.ndarray:
    """[n, 9] int8: 1 where the action's preconditions hold (`spec.legal`) in states [n, 3]."""
    return _MASK_TABLE.take(state_keys(np.asarray(state, np.int64).reshape(-1, 3)), axis=0)


def action_mask(state: tuple[int, int, int]) -> np.ndarray:
    """np.int8 [9] for one state."""
    return action_masks(np.asarray(state))[0].copy()


# --------------------------------------------------------------------------- counter-based randomness

#: The 32-bit halves of a uint64 viewed as two uint32, high half first.
_HIGH_FIRST = slice(None, None, -1) if sys.byteorder == "little" else slice(None)
_C_STREAM = np.uint64(0x9E3779B97F4A7C15)
_C_COLUMN = np.uint64(0xD1B54A32D192ED03)
_MIX1, _MIX2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)


#: `uniforms` hashes this many 64-bit values at a time (about 128 kB: the pieces stay in cache).
HASH_CHUNK = 16384


def uniforms(keys: np.ndarray, streams: np.ndarray, n_columns: int) -> np.ndarray:
    """[len(keys), n_columns] uniforms in [0, 1) with 32-bit resolution: the two halves (high
    first) of a splitmix64 hash of (key, stream, column // 2). Returned as a transposed view of a
    column-major block, so that each column (one draw for every row) is contiguous. The hash
    columns are mixed in place, a few at a time (HASH_CHUNK values), which keeps the passes over
    them in cache."""
    n_hash, b = (n_columns + 1) // 2, len(keys)
    base = keys.astype(np.uint64) + streams.astype(np.uint64) * _C_STREAM
    columns = np.arange(n_hash, dtype=np.uint64)[:, None] * _C_COLUMN
    out = np.empty((n_hash, 2, b))
    step = max(1, HASH_CHUNK // max(b, 1))
    for c in range(0, n_hash, step):
        z = base + columns[c:c + step]
        shifted = np.empty_like(z)
        for shift, mult in ((30, _MIX1), (27, _MIX2), (31, None)):
            np.right_shift(z, np.uint64(shift), out=shifted)
            z ^= shifted
            if mult is not None:
                z *= mult
        chunk = out[c:c + step]
        chunk[...] = z.view(np.uint32).reshape(len(z), b, 2)[:, :, _HIGH_FIRST].transpose(0, 2, 1)
        chunk *= 1.0 / 4294967296.0
    return out.reshape(2 * n_hash, b)[:n_columns].T


def take_in_rows(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """np.take_along_axis(a, idx, axis=1) of a 2-D array, as one take of flat indices (faster)."""
    return a.ravel().take(idx + np.arange(0, a.size, a.shape[1])[:, None])


def stable_argsort_rows(x: np.ndarray) -> np.ndarray:
    """np.argsort(x, axis=1, kind="stable") of a float array: sorted with the faster default
    sort, which gives the same order wherever a row has no ties; rows with ties are sorted again
    stably."""
    order = np.argsort(x, axis=1)
    ranked = take_in_rows(x, order)
    ties = ranked[:, 1:] == ranked[:, :-1]
    if ties.any():
        tied = np.flatnonzero(ties.any(axis=1))
        order[tied] = np.argsort(x[tied], axis=1, kind="stable")
    return order


def sample_scenes(keys: np.ndarray, inventory: Inventory, config: EnvConfig) -> dict[str, np.ndarray]:
    """Goal, ELD's belief and the scene for each episode key (codes, shared by both envs).

    objects [B, n_locations, n_objects] are object codes (index into inventory.objects).
    """
    n_t, n_a, n_l = len(inventory.types), len(inventory.attributes), len(inventory.locations)
    n_o, n_s = n_t * n_a, config.n_objects
    b = len(keys)
    u = uniforms(keys, np.zeros(b, np.int64), N_SCENE_FIXED + n_o)
    gt = (u[:, 0] * n_t).astype(np.int64)
    ga = (u[:, 1] * n_a).astype(np.int64)
    gl = (u[:, 2] * n_l).astype(np.int64)
    guess = (u[:, 4] * n_l).astype(np.int64)
    belief = np.where(u[:, 3] < config.p_know, gl, guess)
    goal_o = gt * n_a + ga
    weight = np.where(np.arange(n_o)[None, :] // n_a == np.arange(n_t)[:, None], config.same_type_weight, 1.0)
    race = -np.log1p(-u[:, N_SCENE_FIXED:]) / weight.take(gt, axis=0)
    race[np.arange(b), goal_o] = np.inf
    order = stable_argsort_rows(race)[:, :n_l * n_s - 1]
    goal_slot = gl * n_s + (u[:, 5] * n_s).astype(np.int64)
    flat = np.arange(n_l * n_s)[None, :]
    rank = flat - (flat > goal_slot[:, None])
    objects = take_in_rows(order, np.minimum(rank, n_l * n_s - 2))
    objects[np.arange(b), goal_slot] = goal_o
    return {"goal_type": gt, "goal_attr": ga, "goal_loc": gl, "goal_obj": goal_o, "belief": belief,
            "objects": objects.reshape(b, n_l, n_s)}


def location_tables(n_locations: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lookup tables over sets of locations as bit masks (bit i = location i): the first
    location not in the set (-1 if none), the set's size, and its k-th location [mask, k]
    (0 where k >= size)."""
    masks = np.arange(2 ** n_locations)
    member = (masks[:, None] >> np.arange(n_locations)) & 1 == 1
    size = member.sum(1)
    first_out = np.where(member.all(1), -1, np.argmax(~member, 1))
    members_first = np.argsort(~member, axis=1, kind="stable")  # a set's locations in order, then the rest
    kth = np.where(np.arange(n_locations)[None, :] < size[:, None], members_first, 0)
    return first_out, size, kth


def opens_first(actions: np.ndarray, held: np.ndarray, opened: np.ndarray) -> np.ndarray:
    """Nothing comes out of a closed location: a verify_object with nothing in hand (`held` < 0) at
    a location HEL has not `opened` only opens it (corpus helpers open before they take out)."""
    return (actions == VERIFY_OBJECT) & (held < 0) & ~opened


def best_slot(objects: np.ndarray, shown: np.ndarray, hyp_type: np.ndarray, hyp_attr: np.ndarray,
              n_attr: int) -> np.ndarray:
    """The object verify_object takes out, per row: objects [B, S] codes at the location, shown
    [B, S]; the best type match, then one not shown yet, then the attribute match, then scene order.
    (Slot by slot, so that each operation runs along the batch: the first slot of top score, as
    np.argmax over the slots would give.)"""
    objs = objects.T
    types = objs // n_attr
    score = ((types == hyp_type).view(np.uint8) * 4 + (~shown.T).view(np.uint8) * 2
             + (objs - types * n_attr == hyp_attr).view(np.uint8))
    best, top = np.zeros(len(objects), np.int64), score[0]
    for s in range(1, len(score)):
        best[score[s] > top] = s
        top = np.maximum(top, score[s])
    return best


def rows_at(a: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """a[rows, cols] of a C-contiguous array a [n, m, ...] (one take of flat indices, which is
    faster than indexing with two arrays)."""
    return a.reshape(a.shape[0] * a.shape[1], *a.shape[2:]).take(rows * a.shape[1] + cols, axis=0)


def location_bits(opened: np.ndarray) -> np.ndarray:
    """The set of opened locations of each row of opened [B, n_locations] as bits (bit i = location i)."""
    bits = opened[:, 0].astype(np.int64)
    for i in range(1, opened.shape[1]):
        bits += opened[:, i] * (1 << i)
    return bits


def any_opened(opened: np.ndarray) -> np.ndarray:
    """Whether each row of opened [B, n_locations] has a location open (column by column: faster
    than a reduction along the short axis)."""
    out = opened[:, 0].copy()
    for i in range(1, opened.shape[1]):
        out |= opened[:, i]
    return out


def memory_flags(hyp: np.ndarray, objects: np.ndarray, seen: np.ndarray, rejected: np.ndarray, opened: np.ndarray,
                 asked_location: np.ndarray, n_attr: int) -> np.ndarray:
    """HEL's memory block [m, 8] (`features.MEMORY_NAMES`) from what it did, saw with its camera and
    believes of ELD's reactions: hypotheses [m, 4], objects / rejected [m, n_locations, n_objects]
    (codes; what HEL believes rejected), seen / opened [m, n_locations] (the locations the camera
    saw into; those HEL opened), how often it asked where. The goal never enters."""
    h_t, h_a, h_l = hyp[:, 0], hyp[:, 1], hyp[:, 2]
    fits = (seen[:, :, None] & ~rejected & (objects // n_attr == h_t[:, None, None])
            & ((h_a[:, None, None] < 0) | (objects % n_attr == h_a[:, None, None])) & (h_t >= 0)[:, None, None])
    fits_at = fits.any(axis=2)  # [m, n_locations]
    here = np.arange(opened.shape[1])[None, :] == h_l[:, None]
    n_rejected = rejected.reshape(len(hyp), -1).sum(1)
    return np.stack([(opened & here).any(1), (fits_at & here).any(1), (fits_at & ~here).any(1), opened.all(1),
                     n_rejected >= 1, n_rejected >= 2, asked_location >= 1, asked_location >= 2],
                    axis=1).astype(np.float32)


PerceiveHook = Callable[[Intent, np.random.Generator], Intent]
BatchPerceiveHook = Callable[[IntentCodes, np.random.Generator], "IntentCodes | Heard"]


def _heard(result: IntentCodes | Heard) -> tuple[IntentCodes, np.ndarray | None]:
    """A hook's result as (codes, confidence or None)."""
    if isinstance(result, Heard):
        return result.codes, np.asarray(result.confidence, np.float64)
    return result, None


def none_codes(b: int) -> IntentCodes:
    """b empty acts (silence: every field -1)."""
    return IntentCodes(*(np.full(b, -1, np.int64) for _ in range(7)))


def deaf(codes: IntentCodes, rng: np.random.Generator) -> IntentCodes:
    """A perceive hook that hears and sees nothing (the deaf evaluation condition)."""
    return none_codes(len(codes.da))


# --------------------------------------------------------------------------- batched environment

class BatchedFindTaskEnv:
    """n Find-task episodes stepped together in numpy (docs/ARCHITECTURE.md, "env").

    reset(seed=s) seeds slot i with s + i (a list gives one seed per slot). With `autoreset`
    a finished slot starts its next episode in the same step (its key drawn from the slot's
    generator); the returned observation is then the new episode's and info["final_obs"]
    holds the step's own. Without it, finished slots stay finished (info["active"] False,
    reward 0, flags False) until reset() or reset_finished().

    info (arrays over slots, describing the step before any autoreset): state [n, 3] (what
    the observation holds: the belief, or the oracle in the ablation), belief_state,
    true_state (oracle comparison), clean_state (the belief had this turn's act been
    perceived without noise and without the error module), injected [n, 3] (the error
    module's flips), clean / perceived (IntentCodes), hypotheses [n, 4] codes (type,
    attribute, location, object in hand; -1 none), hel_action (what HEL's action did: the
    action, acknowledge for an illegal one, search_location for a show at a closed location;
    9 = none yet), hel_target (what HEL's action referred to: a location code for search / verify_location, an object code for verify_object /
    hand_over / put_back, a type code for verify_type, -1 else), belief (ELD's believed
    location), goal_obj, success, illegal, turn, final_obs; plus action_mask [n, 9] int8 and
    active for the returned observations. `perceive(clean_codes, rng)` replaces the built-in
    perception noise when given (`deaf` silences everything); it gets a generator seeded by
    the first slot's reset seed. With `groups` (sizes of consecutive slot groups, summing to
    n) `perceive` is a sequence of hooks, one per group, each called on its group's rows only
    with a generator seeded by the group's first seed: group g then plays exactly what an env
    of its own (its seeds, its hook) would, which lets an evaluation step many runs at once.

    Cost: ELD's head distributions come from a `HeadTable` (the user policy evaluated once on
    every context, shared between envs of the same user), the slots' generators are arrays
    (`PCGStreams`: seeding and key draws for all slots at once), and every array operation
    of a step runs over all running slots at once (no per-episode Python).
    """

    def __init__(self, n: int, config: EnvConfig | None = None, inventory: Inventory | None = None,
                 user: UserPolicy | None = None,
                 perceive: BatchPerceiveHook | Sequence[BatchPerceiveHook] | None = None,
                 autoreset: bool = True, groups: Sequence[int] | None = None) -> None:
        if n < 1:
            raise ValueError("n must be >= 1")
        if groups is None:
            self._hooks: list[BatchPerceiveHook] = [] if perceive is None else [perceive]  # type: ignore[list-item]
            groups = [n]
        else:
            self._hooks = list(perceive or ())  # type: ignore[arg-type]
            if sum(groups) != n or min(groups) < 1 or len(self._hooks) != len(groups):
                raise ValueError("groups must be positive sizes summing to n, with one perceive hook each")
        #: first slot of each group, then n
        self._group_start = np.concatenate([[0], np.cumsum(groups)]).astype(np.int64)
        self.n = n
        self.config = config or EnvConfig()
        self.inventory = inv = inventory or Inventory()
        self.config.check(inv)
        self.autoreset = autoreset
        self.codec = IntentCodec(inv)
        self.dims = Dims.of(inv)
        self.layout = FeatureLayout(inv)
        self.obs_layout = ObservationLayout(inv)
        self.noise = PerceptionNoise(inv, ssre=self.config.ssre, wrong_da=self.config.wrong_da,
                                     wrong_point=self.config.wrong_point)
        self.single_action_space = spaces.Discrete(N_ACTIONS)
        self.single_observation_space = spaces.Box(0.0, 1.0, shape=(self.obs_layout.size,), dtype=np.float32)
        self.action_space = spaces.MultiDiscrete(np.full(n, N_ACTIONS))
        self.observation_space = spaces.Box(0.0, 1.0, shape=(n, self.obs_layout.size), dtype=np.float32)
        self._n_a = len(inv.attributes)
        self._n_l = len(inv.locations)
        ho = ("none",) + tuple(inv.ho_actions)
        ho_always = np.array([h == "none" or h in ELD_HO_ALWAYS for h in ho])
        self._ho_feasible = np.stack([ho_always, ho_always | np.array([h in ELD_HO_OPENED for h in ho])])
        self.user = user or RuleUser(inv)
        self._bucket = turn_buckets(np.arange(self.config.turn_limit + 1))
        self._rows = np.arange(n)
        self._loc_bit = 1 << np.arange(self._n_l)
        self._first_closed, self._n_in, self._kth_in = location_tables(self._n_l)
        # uniform columns a turn uses: noise only with built-in noise, error injection and the camera only when on
        noisy = not self._hooks and self.noise.active
        self._memory_on = self.config.state != "paper"
        self._n_u = (N_UNIFORMS if self._memory_on else U_CAMERA if self.config.error_rate > 0
                     else U_INJECT.start if noisy else U_NOISE.start)
        self._mem = self.obs_layout.slices["memory"]
        self._conf = self.obs_layout.slices["confidence"]
        share, accuracy = np.array(self.config.da_confidence).T
        right, wrong = share * accuracy, share * (1 - accuracy)
        #: cumulative P(bucket | the perceived act is right), P(bucket | wrong)
        self._conf_cum = np.stack([np.cumsum(right) / right.sum(), np.cumsum(wrong) / wrong.sum()])
        self._conf_cum[:, -1] = 1.0
        self._episode_block = n <= EPISODE_BLOCK_MAX_N
        self._streams: PCGStreams | None = None
        self._hook_rngs = [seeding.np_random(None)[0] for _ in self._hooks]
        self._alloc()

    @property
    def user(self) -> UserPolicy:
        """ELD's policy; setting it looks its head table up (`HeadTable.shared`)."""
        return self._user

    @user.setter
    def user(self, user: UserPolicy) -> None:
        self._user = user
        self.head_table = HeadTable.shared(user, self.layout, self._ho_feasible)

    def _alloc(self) -> None:
        n, n_l, n_s = self.n, self._n_l, self.config.n_objects

        def z() -> np.ndarray:
            return np.zeros(n, np.int64)

        self.keys = np.zeros(n, np.uint64)
        self._u_block = np.zeros((n, self.config.turn_limit + 1, self._n_u) if self._episode_block else (0, 0, 0))
        self.turn, self.goal_type, self.goal_attr, self.goal_loc, self.goal_obj = z(), z(), z(), z(), z()
        self.belief = z()
        self.objects = np.zeros((n, n_l, n_s), np.int64)
        self.opened = np.zeros((n, n_l), bool)
        self.shown = np.zeros((n, n_l, n_s), bool)
        # HEL's memory: the locations its camera saw into, the objects it believes rejected, the slot
        # of the object in hand (location * n_objects + slot; -1 none), how often it asked where
        self.seen = np.zeros((n, n_l), bool)
        self.rejected = np.zeros((n, n_l, n_s), bool)
        self.held_slot = np.full(n, -1, np.int64)
        self.asked_location = z()
        self.state, self.hyp = rules.initial(n)
        self.last_hel = np.full(n, HEL_NONE, np.int64)
        self.hel_target = np.full(n, -1, np.int64)
        self.ref = z()
        self.provided = z()  # bits: ELD has given the type (1), attribute (2), location (4)
        self.prev_da = np.full(n, self.codec.n_da, np.int64)
        self.active = np.zeros(n, bool)
        self.obs = np.zeros((n, self.obs_layout.size), np.float32)
        self.clean_state = np.zeros((n, 3), np.int64)
        self.injected = np.zeros((n, 3), bool)
        self._clean, self._perceived = none_codes(n), none_codes(n)

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | Sequence[int | None] | None = None) -> tuple[np.ndarray, dict]:
        if seed is None:
            seeds: list[int | None] = [None] * self.n
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.n)]
        else:
            seeds = [None if s is None else int(s) for s in seed]
            if len(seeds) != self.n:
                raise ValueError(f"need {self.n} seeds, got {len(seeds)}")
        self._streams = PCGStreams(seeds)
        self._hook_rngs = [seeding.np_random(seeds[int(i)])[0] for i in self._group_start[:len(self._hooks)]]
        self._alloc()
        self._start(self._rows)
        return self._returned(np.zeros(self.n, bool), np.zeros(self.n, bool))

    def reset_finished(self) -> tuple[np.ndarray, dict]:
        """Start the next episode in every finished slot (the explicit form of autoreset)."""
        ended = np.flatnonzero(~self.active)
        if len(ended):
            self._start(ended)
        return self._returned(np.zeros(self.n, bool), np.zeros(self.n, bool))

    def restart(self, rows: np.ndarray) -> tuple[np.ndarray, dict]:
        """Start the next episode in `rows` whether or not theirs has finished."""
        self._start(np.asarray(rows, np.int64))
        return self._returned(np.zeros(self.n, bool), np.zeros(self.n, bool))

    def _returned(self, success: np.ndarray, illegal: np.ndarray) -> tuple[np.ndarray, dict]:
        info = self._info(success, illegal)
        info["action_mask"] = action_masks(self._observed_state(slice(None)))
        info["active"] = self.active.copy()
        return self.obs.copy(), info

    def _start(self, rows: np.ndarray) -> None:
        """Begin new episodes in `rows`: fresh keys, scenes, beliefs and ELD's opening act."""
        assert self._streams is not None
        keys = self._streams.keys(rows)  # each slot generator's next integers(0, 2**63)
        self.keys[rows] = keys
        sc = sample_scenes(keys, self.inventory, self.config)
        self.goal_type[rows], self.goal_attr[rows] = sc["goal_type"], sc["goal_attr"]
        self.goal_loc[rows], self.goal_obj[rows] = sc["goal_loc"], sc["goal_obj"]
        self.belief[rows], self.objects[rows] = sc["belief"], sc["objects"]
        self.opened[rows] = False
        self.shown[rows] = False
        self.seen[rows] = False
        self.rejected[rows] = False
        self.held_slot[rows] = -1
        self.asked_location[rows] = 0
        self.state[rows], self.hyp[rows] = rules.initial(len(rows))
        self.last_hel[rows] = HEL_NONE
        self.hel_target[rows] = -1
        self.ref[rows] = REF_NONE
        self.provided[rows] = 0
        self.prev_da[rows] = self.codec.n_da
        self.turn[rows] = 0
        self.active[rows] = True
        if self._episode_block:  # every turn's uniforms at once: streams 1 .. turn_limit + 1
            n_streams = self.config.turn_limit + 1
            streams = np.tile(np.arange(1, n_streams + 1), len(rows))
            self._u_block[rows] = uniforms(np.repeat(keys, n_streams), streams, self._n_u).reshape(
                len(rows), n_streams, self._n_u)
            u = self._u_block[rows, 0]
        else:
            u = uniforms(keys, np.ones(len(rows), np.int64), self._n_u)
        self._user_turn(rows, u, self.state[rows], None)

    def _turn_uniforms(self, sel: np.ndarray | slice) -> np.ndarray:
        """The uniforms of the turn the rows `sel` play now (stream = turn + 2)."""
        if self._episode_block:
            return self._u_block[self._rows[sel], self.turn[sel] + 1]
        return uniforms(self.keys[sel], self.turn[sel] + 2, self._n_u)

    # ------------------------------------------------------------------ state views
    def true_state(self, rows: np.ndarray | slice) -> np.ndarray:
        """The oracle comparison [m, 3] of HEL's hypotheses with ELD's goal and belief."""
        return rules.true_state(self.hyp[rows], self.goal_type[rows], self.belief[rows], self.goal_obj[rows])

    def _observed_state(self, rows: np.ndarray | slice) -> np.ndarray:
        return self.true_state(rows) if self.config.state == "oracle" else self.state[rows]

    # ------------------------------------------------------------------ step
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        if self._streams is None:
            raise RuntimeError("call reset() before step()")
        a_all = np.asarray(actions, dtype=np.int64).reshape(self.n)
        if ((a_all < 0) | (a_all >= N_ACTIONS)).any():
            raise ValueError(f"actions outside Discrete({N_ACTIONS})")
        rewards, success, truncated, illegal = self._advance(a_all)
        info = self._info(success, illegal)
        info["final_obs"] = self.obs.copy()
        ended = np.flatnonzero(success | truncated)
        if len(ended) and self.autoreset:
            self._start(ended)
        info["action_mask"] = action_masks(self._observed_state(slice(None)))
        info["active"] = self.active.copy()
        return self.obs.copy(), rewards, success, truncated, info

    def _advance(self, a_all: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One turn of every running episode under actions `a_all` [n]; finished ones become
        inactive. (reward, success, truncated, illegal) over all slots."""
        rows = np.flatnonzero(self.active)
        rewards = np.zeros(self.n)
        success = np.zeros(self.n, bool)
        truncated = np.zeros(self.n, bool)
        illegal = np.zeros(self.n, bool)
        if len(rows):
            sel = slice(None) if len(rows) == self.n else rows  # views when every episode is running
            rewards[sel], success[sel], truncated[sel], illegal[sel] = self._step_rows(sel, a_all[sel])
            self.active[success | truncated] = False
        return rewards, success, truncated, illegal

    def _step_rows(self, sel: np.ndarray | slice, a: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One turn of the running rows `sel` (a slice or row indices) under actions `a`:
        (reward, success, truncated, illegal)."""
        rows = self._rows[sel]
        idx = np.arange(len(rows))
        u = self._turn_uniforms(sel)
        before = self.state[sel].copy()
        seen = self._observed_state(sel)
        ok = _LEGAL_FLAT.take(a * 27 + state_keys(seen))
        act = np.where(ok, a, ACKNOWLEDGE)  # an illegal action changes nothing: ELD hears "okay"
        hyp = self.hyp[sel]
        h_t, h_a, h_l, held = hyp[:, 0], hyp[:, 1], hyp[:, 2], hyp[:, 3]
        li = np.maximum(h_l, 0)
        opened = self.opened[sel]
        closed = opens_first(act, held, rows_at(opened, idx, li))
        act = np.where(closed, SEARCH_LOCATION, act)
        belief = self.belief[sel]
        goal_l, goal_o = self.goal_loc[sel], self.goal_obj[sel]

        # search_location: the location the user gave, else the first unopened one
        srch = act == SEARCH_LOCATION
        opened_bits = location_bits(opened)
        first = self._first_closed.take(opened_bits)
        first = np.where(first >= 0, first, li)
        x_loc = np.where(((seen[:, 1] == rules.MATCH) | closed) & (h_l >= 0), h_l, first)

        # verify_object: the object in hand again, or the best match at the hypothesised location
        # (the `if`s skip work no row needs, which is most of a small batch's steps)
        take = (act == VERIFY_OBJECT) & (held < 0)
        x_obj = np.full(len(rows), -1)
        if take.any():
            objs_at = rows_at(self.objects, rows, li)
            slot = best_slot(objs_at, rows_at(self.shown, rows, li), h_t, h_a, self._n_a)
            x_obj = np.where(take, rows_at(objs_at, idx, slot), -1)
            flat_slot = li * self.config.n_objects + slot
            self.shown.ravel()[(rows * self._n_l * self.config.n_objects + flat_slot)[take]] = True
            self.held_slot[rows[take]] = flat_slot[take]

        # HEL looks into a location: ELD's belief reacts to what it (does not) see there
        look = srch | take
        if look.any():
            look_loc = np.where(srch, x_loc, li)
            self.opened.ravel()[(rows * self._n_l + look_loc)[look]] = True
            blind = self._memory_on and self.config.camera_miss > 0  # (nothing to see without the memory)
            sees = look & (u[:, U_CAMERA] >= self.config.camera_miss) if blind else look
            self.seen.ravel()[(rows * self._n_l + look_loc)[sees]] = True
            opened_bits |= np.where(look, self._loc_bit.take(look_loc), 0)
            untried = ~(opened_bits | self._loc_bit.take(goal_l)) & self._loc_bit.sum()  # neither opened nor the goal's
            count = self._n_in.take(untried)
            recall = (u[:, U_BELIEF] < self.config.p_recall) | (count == 0)
            choice = (u[:, U_BELIEF_CHOICE] * count).astype(np.int64)
            moved = np.where(recall, goal_l, self._kth_in.ravel().take(untried * self._n_l + choice))
            belief = np.where(look & (look_loc != goal_l) & (look_loc == belief), moved, belief)
            belief = np.where(look & (look_loc == goal_l), goal_l, belief)

        # success, HEL's belief after its own action, the referent it expressed
        success = (act == HAND_OVER) & (held == goal_o)  # for the reward and the episode's end only
        kind = REFERENT_KIND.take(act)
        target = np.where(kind == REFERS_TYPE, h_t, np.where(
            kind == REFERS_LOCATION, np.where(srch, x_loc, h_l), np.where(kind == REFERS_OBJECT,
                                                                          np.where(take, x_obj, held), -1)))
        self.state[sel], self.hyp[sel] = rules.hel_update(self.state[sel], hyp, act, x_loc, x_obj)
        self.held_slot[rows[act == PUT_BACK]] = -1
        self.asked_location[sel] += act == ASK_LOCATION
        self.belief[sel] = belief
        self.last_hel[sel] = act
        self.hel_target[sel] = target
        self.ref[sel] = rules.referent_match(act, target, self.goal_type[sel], belief, goal_o)
        self.turn[sel] += 1

        # ELD responds, unless the task just succeeded (then its act is silence)
        self._user_turn(sel, u, before, ~success if success.any() else None)
        trunc = ~success & (self.turn[sel] >= self.config.turn_limit)
        return reward(self.config.reward, success=success, reached_m=trunc, illegal=~ok), success, trunc, ~ok

    def _set_codes(self, rows: np.ndarray | slice, clean: IntentCodes, perceived: IntentCodes) -> None:
        for dst, src in ((self._clean, clean), (self._perceived, perceived)):
            for d, s in zip(dst, src, strict=True):
                d[rows] = s

    # ------------------------------------------------------------------ ELD's response
    def _user_turn(self, rows: np.ndarray | slice, u: np.ndarray, before: np.ndarray,
                   respond: np.ndarray | None) -> None:
        """Sample, realise, perceive and integrate ELD's act for `rows` (u: their uniforms;
        `before`: HEL's belief at the start of the turn, for the error module; `respond`: the
        rows that answer, None = all; the others stay silent and keep what ELD has said)."""
        c = self.codec
        key = self.layout.context_key(self.last_hel[rows], self.provided[rows], self.prev_da[rows],
                                      self.ref[rows], self._bucket.take(self.turn[rows]))
        heads = self.head_table.sample(key, any_opened(self.opened[rows]).astype(np.intp), u[:, U_HEADS])
        clean = realise_batch(heads, self.goal_type[rows], self.goal_attr[rows], self.belief[rows], c,
                              u[:, U_ELSEWHERE])
        if respond is not None:  # the others are silent (realise_batch's arrays are fresh: set them in place)
            silent = np.flatnonzero(~respond)
            for x in clean:
                x[silent] = -1
        perceived, heard_confidence = self._perceive(rows, clean, u, respond)
        state, hyp, last = self.state[rows], self.hyp[rows], self.last_hel[rows]
        # silence changes nothing (success rows keep their state: the hand-over was the last act)
        given = rules.provided_values(clean, self.dims)
        clean_state, clean_hyp = rules.user_update(state, hyp, last, clean, self.dims, given)
        if perceived is clean:
            new_state, new_hyp = clean_state, clean_hyp
        else:
            new_state, new_hyp = rules.user_update(state, hyp, last, perceived, self.dims)
        self.clean_state[rows] = clean_state
        u_inject = u[:, U_INJECT] if self.config.error_rate > 0 else None
        if u_inject is not None and (u_inject < self.config.error_rate).any():
            new_state, self.injected[rows] = rules.inject(before, new_state, self.config.error_rate, u_inject)
        else:  # no flip drawn (`inject` would change nothing)
            self.injected[rows] = False
        newly_rejected = (new_state[:, 2] == rules.MISMATCH) & (state[:, 2] != rules.MISMATCH) & (new_hyp[:, 3] >= 0)
        if newly_rejected.any():  # HEL believes the object in hand rejected: remembered with its slot
            at = self._rows[rows][newly_rejected]
            at = at[self.held_slot[at] >= 0]
            self.rejected.reshape(len(self.rejected), -1)[at, self.held_slot[at]] = True
        self.state[rows], self.hyp[rows] = new_state, new_hyp
        t, a, loc = given
        self.provided[rows] |= (t >= 0).view(np.uint8) | (a >= 0).view(np.uint8) << 1 | (loc >= 0).view(np.uint8) << 2
        prev_da = np.where(clean.da >= 0, clean.da, c.n_da)
        self.prev_da[rows] = prev_da if respond is None else np.where(respond, prev_da, self.prev_da[rows])
        self._set_codes(rows, clean, perceived)
        self.obs[rows] = self.obs_layout.encode_batch(self._observed_state(rows), perceived)
        if self._memory_on:
            self.obs[rows, self._mem] = self.memory(self._rows[rows])
            self.obs[rows, self._conf] = self.confidence(clean, perceived, u[:, U_CONFIDENCE], heard_confidence)

    def confidence(self, clean: IntentCodes, perceived: IntentCodes, u: np.ndarray,
                   heard: np.ndarray | None = None) -> np.ndarray:
        """The confidence block [m, 4] of perceived acts: the bucket (`confidence_buckets`) of the
        perception's own calibrated probability `heard` where a hook gave one, else a bucket drawn
        from `da_confidence` given whether the perceived act is the clean one, DA and slots (what a
        calibrated perception's confidence says of being right); zero where no DA was perceived."""
        wrong = np.zeros(len(u), np.intp)
        for c, p in zip(clean, perceived, strict=True):
            wrong |= c != p
        bucket = np.minimum((u[:, None] >= self._conf_cum[wrong]).sum(1), 3)
        if heard is not None:
            known = np.isfinite(heard)
            bucket[known] = confidence_buckets(heard[known])
        out = np.zeros((len(u), 4), np.float32)
        spoken = np.flatnonzero(perceived.da >= 0)
        out[spoken, bucket[spoken]] = 1.0
        return out

    def memory(self, rows: np.ndarray) -> np.ndarray:
        """The memory block [m, 8] of `rows` (`memory_flags`)."""
        return memory_flags(self.hyp[rows], self.objects[rows], self.seen[rows], self.rejected[rows],
                            self.opened[rows], self.asked_location[rows], self._n_a)

    def _perceive(self, rows: np.ndarray | slice, clean: IntentCodes, u: np.ndarray,
                  respond: np.ndarray | None) -> tuple[IntentCodes, np.ndarray | None]:
        """What HEL perceives of `clean` (the acts of `rows`): the perceive hooks (called on the
        answering rows only), the built-in noise, or the act itself; and the hooks' confidence
        (`Heard`; None without hooks, NaN where a hook gave none)."""
        if not self._hooks:
            return (self.noise.corrupt_batch(clean, u[:, U_NOISE]) if self.noise.active else clean), None
        if respond is None:
            return self._hear(self._rows[rows], clean)
        out, confidence = none_codes(len(respond)), np.full(len(respond), np.nan)
        answering = np.flatnonzero(respond)
        if len(answering):
            heard, conf = self._hear(self._rows[rows][answering], IntentCodes(*(x[answering] for x in clean)))
            for dst, src in zip(out, heard, strict=True):
                dst[answering] = src
            confidence[answering] = conf
        return out, confidence

    def _hear(self, slots: np.ndarray, clean: IntentCodes) -> tuple[IntentCodes, np.ndarray]:
        """The hooks' perception of the acts `clean` of `slots` (ascending) and its confidence (NaN
        where a hook gave none): each group's hook on its own slots, with its own generator."""
        cut = [0, len(slots)] if len(self._hooks) == 1 else np.searchsorted(slots, self._group_start).tolist()
        out, confidence = none_codes(len(slots)), np.full(len(slots), np.nan)
        for g, (a, b) in enumerate(pairwise(cut)):
            if b > a:
                heard, conf = _heard(self._hooks[g](IntentCodes(*(x[a:b] for x in clean)), self._hook_rngs[g]))
                for dst, src in zip(out, heard, strict=True):
                    dst[a:b] = src
                if conf is not None:
                    confidence[a:b] = conf
        return out, confidence

    # ------------------------------------------------------------------ outputs
    def _info(self, success: np.ndarray, illegal: np.ndarray) -> dict:
        """What happened in the step (before any autoreset)."""
        true = self.true_state(slice(None))
        return {"state": true.copy() if self.config.state == "oracle" else self.state.copy(),
                "belief_state": self.state.copy(),
                "true_state": true, "clean_state": self.clean_state.copy(),
                "injected": self.injected.copy(), "clean": IntentCodes(*(x.copy() for x in self._clean)),
                "perceived": IntentCodes(*(x.copy() for x in self._perceived)),
                "hypotheses": self.hyp.copy(), "hel_action": self.last_hel.copy(),
                "hel_target": self.hel_target.copy(),
                "belief": self.belief.copy(), "goal_obj": self.goal_obj.copy(),
                "success": success.copy(), "illegal": illegal.copy(), "turn": self.turn.copy()}


# --------------------------------------------------------------------------- names of codes

class CodeNames:
    """The names behind a batched env's codes, as `FindTaskEnv`'s info and the MCAP records show
    them (the inventory's tables looked up once)."""

    def __init__(self, inventory: Inventory) -> None:
        self.inventory = inventory
        self.objects = inventory.objects
        self._referents = [rules.referent_values(a, inventory) for a in range(N_ACTIONS + 1)]

    def hypotheses(self, codes: Sequence[int]) -> Hypotheses:
        """HEL's hypotheses (type, attribute, location, object in hand; -1 = none) as names."""
        inv = self.inventory
        t, a, loc, obj = codes
        return Hypotheses(inv.types[t] if t >= 0 else None, inv.attributes[a] if a >= 0 else None,
                          inv.locations[loc] if loc >= 0 else None, self.objects[obj] if obj >= 0 else None)

    def target(self, action: int, target: int) -> str | None:
        """The referent of HEL's action (`info["hel_target"]`; -1 = none) as a name."""
        return None if target < 0 else self._referents[action][target]

    def goal(self, env: BatchedFindTaskEnv, row: int) -> Goal:
        """The goal of slot `row`'s episode."""
        inv = self.inventory
        return Goal(self.objects[int(env.goal_obj[row])], inv.types[int(env.goal_type[row])],
                    inv.attributes[int(env.goal_attr[row])], inv.locations[int(env.goal_loc[row])])


# --------------------------------------------------------------------------- single environment

class FindTaskEnv(gymnasium.Env):
    """One Find-task episode at a time: a `BatchedFindTaskEnv` of one, with names in `info`.

    info: action_mask (np.int8 [9], `spec.legal` on the observed state), clean_intent and
    perceived_intent (ELD's act this turn; Intent() after success), state (the observed
    O_T, L, O ints), true_state (the oracle comparison), clean_state (the belief had the act
    been perceived cleanly), hypotheses (names; `object` = in hand), goal, believed_location
    (ELD's current belief), scene, turn, success, illegal, hel_action (what the action did),
    hel_target (the referent of HEL's action), injected (names of the variables the error module flipped this turn).
    `user` is any UserPolicy (default RuleUser; `simulator=FOLDER` loads a behaviour-cloned
    one); `perceive(clean_intent, rng)` replaces the built-in perception noise.
    """

    metadata = {"render_modes": []}

    def __init__(self, config: EnvConfig | None = None, inventory: Inventory | None = None,
                 user: UserPolicy | None = None, perceive: PerceiveHook | None = None,
                 simulator: str | Path | None = None) -> None:
        if simulator is not None:
            if user is not None:
                raise ValueError("give either user or simulator")
            bc_user = load_user(Path(simulator), inventory)[0]
            inventory, user = inventory or bc_user.inventory, bc_user  # without one: the inventory it was fit on
        inv = inventory or Inventory()
        self.perceive = perceive
        self.batch = BatchedFindTaskEnv(1, config, inv, user, self._batch_hook if perceive else None,
                                        autoreset=False)
        self.config, self.inventory, self.user = self.batch.config, inv, self.batch.user
        self.codec = self.batch.codec
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = self.batch.single_observation_space
        self._seeded = False
        self.goal: Goal | None = None
        self.scene: Scene | None = None
        self._names = CodeNames(inv)

    def _batch_hook(self, codes: IntentCodes, rng: np.random.Generator) -> IntentCodes:
        assert self.perceive is not None
        return self.codec.encode_many([self.perceive(i, rng) for i in self.codec.decode_many(codes)])

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if seed is not None or not self._seeded:
            obs, _ = self.batch.reset(seed=[seed])
            self._seeded = True
        else:
            obs, _ = self.batch.restart(np.array([0]))
        b, inv, objs = self.batch, self.inventory, self._names.objects
        self.scene = Scene(tuple(inv.locations), tuple(tuple(objs[c] for c in row) for row in b.objects[0]))
        self.goal = self._names.goal(b, 0)
        return obs[0], self._single_info(False, False)

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self.goal is None or not self.batch.active[0]:
            raise RuntimeError("call reset() before step() (the episode has ended)")
        a = int(action)
        if not 0 <= a < N_ACTIONS:
            raise ValueError(f"action {action!r} outside Discrete({N_ACTIONS})")
        rew, success, truncated, illegal = self.batch._advance(np.array([a]))  # no batch info dict to build
        ok = bool(success[0])
        return self.batch.obs[0].copy(), float(rew[0]), ok, bool(truncated[0]), self._single_info(ok, bool(illegal[0]))

    def action_masks(self) -> np.ndarray:
        """bool [9]: the actions whose preconditions hold now (what sb3-contrib's MaskablePPO asks for)."""
        state = self.batch.true_state(slice(None))[0] if self.config.state == "oracle" else self.batch.state[0]
        return action_masks(state[None, :])[0].astype(bool)

    def _single_info(self, success: bool, illegal: bool) -> dict:
        """The info dict, read from the batch of one's current arrays."""
        b, inv, c = self.batch, self.inventory, self.codec
        true = b.true_state(slice(None))[0]
        state = true if self.config.state == "oracle" else b.state[0]
        last = int(b.last_hel[0])
        return {"action_mask": action_masks(state[None, :])[0],
                "clean_intent": c.decode([x[0] for x in b._clean]),
                "perceived_intent": c.decode([x[0] for x in b._perceived]),
                "state": tuple(state.tolist()), "true_state": tuple(true.tolist()),
                "clean_state": tuple(b.clean_state[0].tolist()),
                "hypotheses": self._names.hypotheses(b.hyp[0].tolist()),
                "goal": self.goal, "believed_location": inv.locations[int(b.belief[0])],
                "scene": self.scene, "turn": int(b.turn[0]), "success": success,
                "illegal": illegal, "hel_action": last,
                "hel_target": self._names.target(last, int(b.hel_target[0])),
                "injected": tuple(v for v, f in zip(("O_T", "L", "O"), b.injected[0].tolist(), strict=True) if f)}
