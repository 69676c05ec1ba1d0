"""The Find-task environment: HEL (the agent) helps a simulated ELD find an object.

`FindTaskEnv` is a `gymnasium.Env` (id ``corpus_tools/FindTask-v0``);
`BatchedFindTaskEnv` steps n episodes at once in numpy with identical
semantics (same seeds and actions give the same observations, rewards and
flags; a test checks it).

One step = one turn: HEL acts (action id = `spec.HEL_ACTIONS`), then ELD
responds, the response passes perception (noise or a `perceive` hook) and
HEL's tracker integrates it (with optional error injection). Reset plays
ELD's opening act. The observation is the IM state HEL carries into its
decision (O_T, L, O one-hot, i.e. after the latest user act) plus the
perceived user act:

    [0:9)    state     O_T, L, O, each (unknown, match, mismatch)
    [9:22)   da        perceived DA: the 12 inventory tags, 21 = none (silence)
    [22:25)  slots     perceived speech slots present: type, attribute, location
    [25:28)  point     pointing present, at a location, at an object
    [28:35)  ho        ELD's H-O action: none, then the inventory's H-O actions

(offsets for the default inventory; `ObservationLayout` computes them).
Reward: `spec.reward` (an illegal action costs -Z, changes nothing, counts as
a turn, and ELD still responds as to an acknowledgement). `terminated` on
success (handing over the goal object), `truncated` at `max_turns` turns.

The world: per episode a goal object at its location, `n_objects` objects
per location (distractors drawn without replacement, goal-type objects
weighted up, so same-type objects in other colours are common). ELD knows
the location with probability `p_know`, else guesses uniformly (possibly
right). When HEL opens (or takes an object out of) the location ELD believes
in and the goal is not there, ELD's belief moves to the true location with
probability `p_recall`, else to an untried location; when HEL opens the goal's
location ELD sees the object and believes it is there. HEL's targets:
search_location opens the hypothesised location (the first unopened one when
L is UNKNOWN); verify_object shows the object in hand again, or takes out the
best match at the hypothesised location (type match, then not yet shown,
then attribute match, then scene order).

Randomness: each episode has a 64-bit key drawn from the env's `np_random`
(gymnasium seeding); all draws inside the episode are a counter-based hash of
(key, turn, column), so the batched version reproduces the single one.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

from corpus_tools.core.config import Inventory
from corpus_tools.core.spec import (
    N_ACTIONS,
    Intent,
    IntentCodec,
    IntentCodes,
    RewardConfig,
    legal,
    reward,
)
from corpus_tools.dialogue.belief import (
    ACKNOWLEDGE,
    HAND_OVER,
    PUT_BACK,
    REF_MATCH,
    REF_MISMATCH,
    REF_NONE,
    SEARCH_LOCATION,
    VERIFY_LOCATION,
    VERIFY_OBJECT,
    VERIFY_TYPE,
    Goal,
    Hypotheses,
    Scene,
    StateTracker,
)
from corpus_tools.dialogue.features import HEL_NONE, FeatureLayout, ObservationLayout
from corpus_tools.env.noise import ErrorInjector, PerceptionNoise, kth_true
from corpus_tools.simulator.usermodel import (
    RuleUser,
    UserPolicy,
    realise_batch,
    realise_u,
    sample_heads,
    sample_heads_row,
)

ENV_ID = "corpus_tools/FindTask-v0"

# Uniform columns per turn (stream = turn index after HEL's action + 1; the opening act uses stream 1).
U_ERR_APPLY, U_ERR_CHOICE, U_BELIEF, U_BELIEF_CHOICE = 0, 1, 2, 3
U_HEADS = slice(4, 10)
U_ELSEWHERE = 10
U_NOISE = slice(11, 23)
U_INJ_TYPE, U_INJ_TYPE_CHOICE, U_INJ_LOC, U_INJ_LOC_CHOICE = 23, 24, 25, 26
N_UNIFORMS = 27
# Scene columns (stream 0): goal type, attribute, location, knows?, guess, goal slot, then one per object.
N_SCENE_FIXED = 6


@dataclass(frozen=True)
class EnvConfig:
    """Environment hyperparameters. Rates of 0 switch a component off.

    reward: the paper's reward (r, Z, M). max_turns: episode limit (default M).
    p_know: ELD knows where the goal is (else guesses). p_recall: after HEL shows ELD's
    guessed location is wrong, ELD names the true location (else another untried one).
    n_objects: objects per location (>= 2). same_type_weight: sampling weight of goal-type
    distractors relative to others. error_rate: error injection (0.25 in the paper's
    DAgger). ssre / wrong_da / wrong_point: perception noise (the user study had
    0.064 / 0.151 / 0.136).
    """

    reward: RewardConfig = field(default_factory=RewardConfig)
    max_turns: int | None = None
    p_know: float = 0.7
    p_recall: float = 0.5
    n_objects: int = 3
    same_type_weight: float = 3.0
    error_rate: float = 0.0
    ssre: float = 0.0
    wrong_da: float = 0.0
    wrong_point: float = 0.0

    @property
    def turn_limit(self) -> int:
        return self.max_turns if self.max_turns is not None else self.reward.max_turns

    def check(self, inventory: Inventory) -> None:
        """Raise ValueError for settings the scene cannot satisfy."""
        n_loc, n_obj = len(inventory.locations), len(inventory.objects)
        if not 2 <= self.n_objects <= n_obj // n_loc:
            raise ValueError(f"n_objects must lie in [2, {n_obj // n_loc}] for this inventory")
        if self.turn_limit < 1:
            raise ValueError("max_turns must be >= 1")
        for name in ("p_know", "p_recall", "error_rate", "ssre", "wrong_da", "wrong_point"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1]")





#: legal(action, O_T, L, O) as a lookup table [action, o_t, l, o].
LEGAL = np.array([[[[legal(a, ot, lo, ob) for ob in range(3)] for lo in range(3)] for ot in range(3)]
                  for a in range(N_ACTIONS)])
_MASKS = {(ot, lo, ob): LEGAL[:, ot, lo, ob].astype(np.int8)
          for ot in range(3) for lo in range(3) for ob in range(3)}


_MASK_TABLE = LEGAL.reshape(N_ACTIONS, 27).T.astype(np.int8).copy()


def action_mask(state: tuple[int, int, int]) -> np.ndarray:
    """np.int8 [9]: 1 where the action's preconditions hold (`spec.legal`)."""
    return _MASKS[(int(state[0]), int(state[1]), int(state[2]))].copy()


# --------------------------------------------------------------------------- counter-based randomness

_LOW32 = np.uint64(0xFFFFFFFF)
_C_STREAM = np.uint64(0x9E3779B97F4A7C15)
_C_COLUMN = np.uint64(0xD1B54A32D192ED03)
_MIX1, _MIX2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)


def uniforms(keys: np.ndarray, streams: np.ndarray, n_columns: int) -> np.ndarray:
    """[len(keys), n_columns] uniforms in [0, 1) with 32-bit resolution: the two halves of a
    splitmix64 hash of (key, stream, column // 2)."""
    n_hash = (n_columns + 1) // 2
    z = (keys.astype(np.uint64)[:, None] + streams.astype(np.uint64)[:, None] * _C_STREAM
         + np.arange(n_hash, dtype=np.uint64)[None, :] * _C_COLUMN)
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    z = z ^ (z >> np.uint64(31))
    out = np.empty((len(keys), 2 * n_hash))
    out[:, 0::2] = z >> np.uint64(32)
    out[:, 1::2] = z & _LOW32
    out *= 1.0 / 4294967296.0
    return out[:, :n_columns]


def draw_key(rng: np.random.Generator) -> int:
    """An episode key from the env's seeded generator."""
    return int(rng.integers(0, 2**63, dtype=np.int64))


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
    weight = np.where(np.arange(n_o)[None, :] // n_a == gt[:, None], config.same_type_weight, 1.0)
    race = -np.log1p(-u[:, N_SCENE_FIXED:]) / weight
    race[np.arange(b), goal_o] = np.inf
    order = np.argsort(race, axis=1, kind="stable")[:, :n_l * n_s - 1]
    goal_slot = gl * n_s + (u[:, 5] * n_s).astype(np.int64)
    flat = np.arange(n_l * n_s)[None, :]
    rank = flat - (flat > goal_slot[:, None])
    objects = np.take_along_axis(order, np.minimum(rank, n_l * n_s - 2), axis=1)
    objects[np.arange(b), goal_slot] = goal_o
    return {"goal_type": gt, "goal_attr": ga, "goal_loc": gl, "goal_obj": goal_o, "belief": belief,
            "objects": objects.reshape(b, n_l, n_s)}


PerceiveHook = Callable[[Intent, np.random.Generator], Intent]
BatchPerceiveHook = Callable[[IntentCodes, np.random.Generator], IntentCodes]


# --------------------------------------------------------------------------- single environment

class FindTaskEnv(gymnasium.Env):
    """One Find-task episode at a time (see the module docstring for the semantics).

    info: action_mask (np.int8 [9], `spec.legal` on `state`), clean_intent and
    perceived_intent (ELD's act this turn; Intent() after success), state (O_T, L, O
    ints), hypotheses, goal, believed_location (ELD's current belief), scene, turn,
    success, illegal, hel_target (what HEL's action acted on), errors (tuple of
    (variable, clean value, injected value) for this turn's error injections).
    `user` is any UserPolicy (default RuleUser); `perceive(clean_intent, np_random)`
    replaces the built-in perception noise when given (a hook drawing from np_random
    also shifts the keys of later unseeded episodes, so the batched twin then differs).
    """

    metadata = {"render_modes": []}

    def __init__(self, config: EnvConfig | None = None, inventory: Inventory | None = None,
                 user: UserPolicy | None = None, perceive: PerceiveHook | None = None) -> None:
        self.config = config or EnvConfig()
        self.inventory = inv = inventory or Inventory()
        self.config.check(inv)
        self.user = user or RuleUser(inv)
        self.layout = FeatureLayout(inv)
        self.obs_layout = ObservationLayout(inv)
        self.noise = PerceptionNoise(inv, ssre=self.config.ssre, wrong_da=self.config.wrong_da,
                                     wrong_point=self.config.wrong_point)
        self.injector = ErrorInjector(self.config.error_rate)
        self.perceive = perceive
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = spaces.Box(0.0, 1.0, shape=(self.obs_layout.size,), dtype=np.float32)
        self._loc_index = {loc: i for i, loc in enumerate(inv.locations)}
        self._other_types = {t: tuple(x for x in inv.types if x != t) for t in inv.types}
        self._other_locs = {loc: tuple(x for x in inv.locations if x != loc) for loc in inv.locations}
        self._tracker: StateTracker | None = None

    # ------------------------------------------------------------------ episode set-up
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        inv = self.inventory
        self._key = np.array([draw_key(self.np_random)], dtype=np.uint64)
        sc = sample_scenes(self._key, inv, self.config)
        objs = inv.objects
        self.scene = Scene(tuple(inv.locations), tuple(tuple(objs[c] for c in row) for row in sc["objects"][0]))
        self.goal = Goal(objs[int(sc["goal_obj"][0])], inv.types[int(sc["goal_type"][0])],
                         inv.attributes[int(sc["goal_attr"][0])], inv.locations[int(sc["goal_loc"][0])])
        self._goal_li = int(sc["goal_loc"][0])
        self._tracker = StateTracker(self.goal, inv.locations[int(sc["belief"][0])], inv)
        self._opened = [False] * len(inv.locations)
        self._shown: set[tuple[int, int]] = set()
        self._provided = [False, False, False]
        self._prev_da: str | None = None
        self._turn = 0
        self._done = False
        limit = self.config.turn_limit
        self._u = uniforms(np.repeat(self._key, limit + 1), np.arange(1, limit + 2), N_UNIFORMS).tolist()
        u = self._uniforms(1)
        errors: list[tuple[str, str | None, str | None]] = []
        clean, perceived = self._user_turn(None, REF_NONE, u, errors)
        return self._observe(perceived), self._info(clean, perceived, errors, False, False, None)

    def _uniforms(self, stream: int) -> list[float]:
        return self._u[stream - 1]

    # ------------------------------------------------------------------ one turn
    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self._tracker is None or self._done:
            raise RuntimeError("call reset() before step() (the episode has ended)")
        a = int(action)
        if not 0 <= a < N_ACTIONS:
            raise ValueError(f"action {action!r} outside Discrete({N_ACTIONS})")
        tr = self._tracker
        u = self._uniforms(self._turn + 2)
        errors: list[tuple[str, str | None, str | None]] = []
        illegal = not legal(a, *tr.state)
        target = None
        if illegal:
            tr.observe_hel(ACKNOWLEDGE)
            ref, user_hel = REF_NONE, ACKNOWLEDGE
        else:
            target = self._hel_target(a, u, errors)
            tr.observe_hel(a, target)
            target = tr.last_target
            ref, user_hel = tr.referent_match(), a
        self._turn += 1
        success = tr.success
        if success:
            clean = perceived = Intent()
        else:
            clean, perceived = self._user_turn(user_hel, ref, u, errors)
        truncated = not success and self._turn >= self.config.turn_limit
        self._done = success or truncated
        rew = reward(self.config.reward, success=success, reached_m=truncated, illegal=illegal)
        info = self._info(clean, perceived, errors, success, illegal, target)
        return self._observe(perceived), float(rew), success, truncated, info

    def _hel_target(self, a: int, u: list[float], errors: list) -> str | None:
        """HEL's physical target for search_location / verify_object (with error injection)."""
        tr = self._tracker
        hyp = tr.hyp
        if a == SEARCH_LOCATION:
            if hyp.location is not None:
                li = self._loc_index[hyp.location]
            else:
                li = next((i for i, o in enumerate(self._opened) if not o), 0)
            x = self.inventory.locations[li]
            clean, x = self.injector.inject_u(hyp.location, x, tr.believed_location,
                                              self._other_locs[tr.believed_location],
                                              u[U_ERR_APPLY], u[U_ERR_CHOICE])
            if clean != x:
                errors.append(("L", clean, x))
            self._look_into(self._loc_index[x], u)
            return x
        if a == VERIFY_OBJECT and hyp.object is None:
            li = self._loc_index[hyp.location]
            objs = self.scene.objects[li]
            slot = self._best_slot(li, objs, hyp)
            goal_obj = self.goal.object
            if objs[slot] == goal_obj and self.injector.rate > 0:
                wrong = [j for j, o in enumerate(objs) if o != goal_obj]
                _, slot2 = self.injector.inject_u(None, slot, slot, wrong, u[U_ERR_APPLY], u[U_ERR_CHOICE])
                if slot2 != slot:
                    errors.append(("O", objs[slot], objs[slot2]))
                    slot = slot2
            self._shown.add((li, slot))
            self._look_into(li, u)
            return objs[slot]
        return None

    def _best_slot(self, li: int, objs: tuple[str, ...], hyp: Hypotheses) -> int:
        best, best_score = 0, -1
        for j, obj in enumerate(objs):
            attr, _, typ = obj.partition("-")
            score = 4 * (typ == hyp.type) + 2 * ((li, j) not in self._shown) + (attr == hyp.attribute)
            if score > best_score:
                best, best_score = j, score
        return best

    def _look_into(self, li: int, u: list[float]) -> None:
        """HEL opened location `li`: ELD's belief reacts to what it (does not) see there."""
        tr = self._tracker
        self._opened[li] = True
        locs = self.inventory.locations
        if li == self._goal_li:
            tr.believed_location = self.goal.location
        elif locs[li] == tr.believed_location:
            untried = [j for j, o in enumerate(self._opened) if not o and j != self._goal_li]
            if u[U_BELIEF] < self.config.p_recall or not untried:
                tr.believed_location = self.goal.location
            else:
                tr.believed_location = locs[untried[int(u[U_BELIEF_CHOICE] * len(untried))]]

    def _user_turn(self, hel: int | None, ref: int, u: list[float], errors: list) -> tuple[Intent, Intent]:
        """ELD's act in response to HEL's action `hel`: sample, realise, perceive, integrate."""
        tr = self._tracker
        feats = self.layout.encode(hel, tr.state, self._provided, self._prev_da, ref, self._turn)
        da, slots, point, ho = sample_heads_row(self.user.probs(feats[None]), u[U_HEADS])
        clean = realise_u(da, slots, point, ho, self.goal, tr.believed_location, self.inventory, u[U_ELSEWHERE])
        if self.perceive is not None:
            perceived = self.perceive(clean, self.np_random)
        elif self.noise.active:
            perceived = self.noise.corrupt_u(clean, u[U_NOISE])
        else:
            perceived = clean
        if self.injector.rate > 0:
            tr.observe_user(perceived, lambda old, new: self._inject_user(old, new, u, errors))
        else:
            tr.observe_user(perceived)
        self._note_provided(clean)
        self._prev_da = clean.da
        return clean, perceived

    def _inject_user(self, old: Hypotheses, new: Hypotheses, u: list[float], errors: list) -> Hypotheses:
        tr = self._tracker
        _, t = self.injector.inject_u(old.type, new.type, self.goal.type, self._other_types[self.goal.type],
                                      u[U_INJ_TYPE], u[U_INJ_TYPE_CHOICE])
        belief = tr.believed_location
        _, loc = self.injector.inject_u(old.location, new.location, belief, self._other_locs[belief],
                                        u[U_INJ_LOC], u[U_INJ_LOC_CHOICE])
        if t != new.type:
            errors.append(("O_T", new.type, t))
        if loc != new.location:
            errors.append(("L", new.location, loc))
        return new._replace(type=t, location=loc)

    def _note_provided(self, clean: Intent) -> None:
        p = self._provided
        point = clean.point_target
        point_obj = point is not None and point not in self._loc_index
        p[0] = p[0] or clean.type is not None or clean.object is not None or point_obj
        p[1] = p[1] or clean.attribute is not None or clean.object is not None or point_obj
        p[2] = p[2] or clean.location is not None or (point is not None and not point_obj)

    # ------------------------------------------------------------------ outputs
    def _observe(self, perceived: Intent) -> np.ndarray:
        return self.obs_layout.encode(self._tracker.state, perceived)

    def _info(self, clean: Intent, perceived: Intent, errors: list, success: bool, illegal: bool,
              target: str | None) -> dict:
        tr = self._tracker
        state = tr.state
        return {"action_mask": action_mask(state), "clean_intent": clean, "perceived_intent": perceived,
                "state": tuple(int(v) for v in state), "hypotheses": tr.hyp, "goal": self.goal,
                "believed_location": tr.believed_location, "scene": self.scene, "turn": self._turn,
                "success": success, "illegal": illegal, "hel_target": target, "errors": tuple(errors)}


# --------------------------------------------------------------------------- batched environment

class BatchedFindTaskEnv:
    """n Find-task episodes stepped together in numpy (same semantics as FindTaskEnv).

    reset(seed=s) seeds slot i like FindTaskEnv.reset(seed=s + i) (a list gives one seed per
    slot). With `autoreset` a finished slot starts its next episode in the same step (its key
    drawn from the slot's generator, like FindTaskEnv.reset() without a seed); the returned
    observation is then the new episode's and info["final_obs"] holds the step's own. Without
    it, finished slots stay finished (info["active"] False, reward 0, flags False) until
    reset() or reset_finished().

    info (arrays over slots, describing the step before any autoreset): state [n, 3],
    clean / perceived (IntentCodes), hypotheses [n, 4] codes (type, attribute, location,
    object; -1 none), belief, goal_obj, success, illegal, turn, final_obs; plus action_mask
    [n, 9] int8 and active for the returned observations. `perceive(clean_codes, rng)`
    replaces the built-in perception noise when given.
    """

    def __init__(self, n: int, config: EnvConfig | None = None, inventory: Inventory | None = None,
                 user: UserPolicy | None = None, perceive: BatchPerceiveHook | None = None,
                 autoreset: bool = True) -> None:
        if n < 1:
            raise ValueError("n must be >= 1")
        self.n = n
        self.config = config or EnvConfig()
        self.inventory = inv = inventory or Inventory()
        self.config.check(inv)
        self.user = user or RuleUser(inv)
        self.autoreset = autoreset
        self.perceive = perceive
        self.codec = IntentCodec(inv)
        self.layout = FeatureLayout(inv)
        self.obs_layout = ObservationLayout(inv)
        self.noise = PerceptionNoise(inv, ssre=self.config.ssre, wrong_da=self.config.wrong_da,
                                     wrong_point=self.config.wrong_point)
        self.injector = ErrorInjector(self.config.error_rate)
        self.single_action_space = spaces.Discrete(N_ACTIONS)
        self.single_observation_space = spaces.Box(0.0, 1.0, shape=(self.obs_layout.size,), dtype=np.float32)
        self.action_space = spaces.MultiDiscrete(np.full(n, N_ACTIONS))
        self.observation_space = spaces.Box(0.0, 1.0, shape=(n, self.obs_layout.size), dtype=np.float32)
        self._n_a = len(inv.attributes)
        self._n_l = len(inv.locations)
        self._reply_n = inv.da_tags.index("reply-n") if "reply-n" in inv.da_tags else -2
        self._obj_type = np.arange(len(inv.objects)) // self._n_a
        self._obj_attr = np.arange(len(inv.objects)) % self._n_a
        self._rows = np.arange(n)
        self._rngs: list[np.random.Generator] = []
        self._hook_rng = seeding.np_random(None)[0]
        self._alloc()

    def _alloc(self) -> None:
        n, n_l, n_s = self.n, self._n_l, self.config.n_objects

        def z() -> np.ndarray:
            return np.zeros(n, np.int64)

        self.keys = np.zeros(n, np.uint64)
        self.turn, self.goal_type, self.goal_attr, self.goal_loc, self.goal_obj = z(), z(), z(), z(), z()
        self.belief = z()
        self.objects = np.zeros((n, n_l, n_s), np.int64)
        self.opened = np.zeros((n, n_l), bool)
        self.shown = np.zeros((n, n_l, n_s), bool)
        self.hyp = np.full((n, 4), -1, np.int64)  # type, attribute, location, object
        self.last_hel = np.full(n, HEL_NONE, np.int64)
        self.ref = z()
        self.provided = np.zeros((n, 3), bool)
        self.prev_da = np.full(n, self.codec.n_da, np.int64)
        self.active = np.zeros(n, bool)
        self.obs = np.zeros((n, self.obs_layout.size), np.float32)
        self._clean, self._perceived = self._none_codes(n), self._none_codes(n)

    @staticmethod
    def _none_codes(b: int) -> IntentCodes:
        return IntentCodes(*(np.full(b, -1, np.int64) for _ in range(7)))

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | Sequence[int] | None = None) -> tuple[np.ndarray, dict]:
        if seed is None:
            seeds: list[int | None] = [None] * self.n
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.n)]
        else:
            seeds = [int(s) for s in seed]
            if len(seeds) != self.n:
                raise ValueError(f"need {self.n} seeds, got {len(seeds)}")
        self._rngs = [seeding.np_random(s)[0] for s in seeds]
        self._hook_rng = seeding.np_random(None if seed is None else seeds[0])[0]
        self._alloc()
        self._start(self._rows)
        state = self._state(slice(None))
        info = self._info(np.zeros(self.n, bool), np.zeros(self.n, bool), state)
        info["action_mask"] = self._mask(state)
        info["active"] = self.active.copy()
        return self.obs.copy(), info

    def reset_finished(self) -> tuple[np.ndarray, dict]:
        """Start the next episode in every finished slot (the explicit form of autoreset)."""
        ended = np.flatnonzero(~self.active)
        if len(ended):
            self._start(ended)
        state = self._state(slice(None))
        info = self._info(np.zeros(self.n, bool), np.zeros(self.n, bool), state)
        info["action_mask"] = self._mask(state)
        info["active"] = self.active.copy()
        return self.obs.copy(), info

    def _start(self, rows: np.ndarray) -> None:
        """Begin new episodes in `rows`: fresh keys, scenes, trackers and ELD's opening act."""
        self.keys[rows] = np.array([draw_key(self._rngs[i]) for i in rows], dtype=np.uint64)
        sc = sample_scenes(self.keys[rows], self.inventory, self.config)
        self.goal_type[rows], self.goal_attr[rows] = sc["goal_type"], sc["goal_attr"]
        self.goal_loc[rows], self.goal_obj[rows] = sc["goal_loc"], sc["goal_obj"]
        self.belief[rows], self.objects[rows] = sc["belief"], sc["objects"]
        self.opened[rows] = False
        self.shown[rows] = False
        self.hyp[rows] = -1
        self.last_hel[rows] = HEL_NONE
        self.ref[rows] = REF_NONE
        self.provided[rows] = False
        self.prev_da[rows] = self.codec.n_da
        self.turn[rows] = 0
        self.active[rows] = True
        u = uniforms(self.keys[rows], np.ones(len(rows), np.int64), N_UNIFORMS)
        clean, perceived = self._user_turn(rows, u)
        self._set_codes(rows, clean, perceived)
        self.obs[rows] = self.obs_layout.encode_batch(self._state(rows), perceived)

    def _set_codes(self, rows: np.ndarray | slice, clean: IntentCodes, perceived: IntentCodes) -> None:
        for dst, src in ((self._clean, clean), (self._perceived, perceived)):
            for d, s in zip(dst, src, strict=True):
                d[rows] = s

    # ------------------------------------------------------------------ state helpers
    def _state(self, rows: np.ndarray | slice) -> np.ndarray:
        """[m, 3] Var codes (0 unknown, 1 match, 2 mismatch) of O_T, L, O."""
        h = self.hyp[rows]
        out = np.empty((len(h), 3), np.int64)
        for i, (col, target) in enumerate(((0, self.goal_type[rows]), (2, self.belief[rows]),
                                           (3, self.goal_obj[rows]))):
            v = h[:, col]
            out[:, i] = (v >= 0) * (1 + (v != target))
        return out

    @staticmethod
    def _ref(target: np.ndarray, wanted: np.ndarray) -> np.ndarray:
        return np.where(target < 0, REF_NONE, np.where(target == wanted, REF_MATCH, REF_MISMATCH))

    # ------------------------------------------------------------------ step
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        if not self._rngs:
            raise RuntimeError("call reset() before step()")
        a_all = np.asarray(actions, dtype=np.int64).reshape(self.n)
        if ((a_all < 0) | (a_all >= N_ACTIONS)).any():
            raise ValueError(f"actions outside Discrete({N_ACTIONS})")
        rows = np.flatnonzero(self.active)
        rewards = np.zeros(self.n)
        success = np.zeros(self.n, bool)
        truncated = np.zeros(self.n, bool)
        illegal_all = np.zeros(self.n, bool)
        if len(rows):
            self._step_rows(rows, a_all[rows], rewards, success, truncated, illegal_all)
        done = success | truncated
        state = self._state(slice(None))
        info = self._info(success, illegal_all, state)
        info["final_obs"] = self.obs.copy()
        if done.any():
            ended = np.flatnonzero(done)
            self.active[ended] = False
            if self.autoreset:
                self._start(ended)
                state = self._state(slice(None))
        info["action_mask"] = self._mask(state)
        info["active"] = self.active.copy()
        return self.obs.copy(), rewards, success, truncated, info

    def _step_rows(self, rows: np.ndarray, a: np.ndarray, rewards: np.ndarray, success_out: np.ndarray,
                   truncated_out: np.ndarray, illegal_out: np.ndarray) -> None:
        n_l = self._n_l
        m = len(rows)
        idx = np.arange(m)
        sel = slice(None) if m == self.n else rows  # a view when every episode is running
        u = uniforms(self.keys[sel], self.turn[sel] + 2, N_UNIFORMS)
        st = self._state(sel)
        ok = LEGAL[a, st[:, 0], st[:, 1], st[:, 2]]
        hyp = self.hyp[sel]
        h_t, h_a, h_l, h_o = hyp[:, 0].copy(), hyp[:, 1].copy(), hyp[:, 2].copy(), hyp[:, 3].copy()
        belief = self.belief[sel].copy()
        goal_l, goal_o = self.goal_loc[sel], self.goal_obj[sel]
        opened = self.opened[sel]

        # search_location: target, error injection
        srch = ok & (a == SEARCH_LOCATION)
        unopened = ~opened
        first = np.where(unopened.any(1), np.argmax(unopened, 1), 0)
        x_loc = np.where(h_l >= 0, h_l, first)
        cand_l = np.arange(n_l)[None, :] != belief[:, None]
        _, x_loc2, applied_l = self.injector.inject_batch(np.where(srch, h_l, -1), np.where(srch, x_loc, -1),
                                                          belief, cand_l, u[:, U_ERR_APPLY], u[:, U_ERR_CHOICE])
        x_loc = np.where(applied_l, x_loc2, x_loc)

        # verify_object: best match at the hypothesised location, error injection
        take = ok & (a == VERIFY_OBJECT) & (h_o < 0)
        li = np.maximum(h_l, 0)
        objs_at = self.objects[rows, li]
        shown_at = self.shown[rows, li]
        score = (4 * (self._obj_type[objs_at] == h_t[:, None]) + 2 * ~shown_at
                 + (self._obj_attr[objs_at] == h_a[:, None]))
        slot = np.argmax(score, axis=1)
        x_obj = objs_at[idx, slot]
        cand_o = objs_at != goal_o[:, None]
        _, slot2, applied_o = self.injector.inject_batch(np.full(m, -1), np.where(take, x_obj, -1), goal_o,
                                                         cand_o, u[:, U_ERR_APPLY], u[:, U_ERR_CHOICE])
        slot = np.where(applied_o, slot2, slot)
        x_obj = objs_at[idx, slot]
        shown_rows = self.shown[sel]
        shown_rows[idx[take], li[take], slot[take]] = True
        self.shown[sel] = shown_rows

        # HEL looks into a location: ELD's belief reacts
        look = srch | take
        look_loc = np.where(srch, x_loc, li)
        opened[idx[look], look_loc[look]] = True
        untried = ~opened & (np.arange(n_l)[None, :] != goal_l[:, None])
        count = untried.sum(1)
        recall = (u[:, U_BELIEF] < self.config.p_recall) | (count == 0)
        moved = np.where(recall, goal_l, kth_true(untried | (count == 0)[:, None],
                                                  (u[:, U_BELIEF_CHOICE] * count).astype(np.int64)))
        belief = np.where(look & (look_loc != goal_l) & (look_loc == belief), moved, belief)
        belief = np.where(look & (look_loc == goal_l), goal_l, belief)

        # hypotheses after HEL's action, referent match, success
        h_l = np.where(srch, x_loc, h_l)
        held_before = h_o.copy()
        h_o = np.where(take, x_obj, h_o)
        h_o = np.where(ok & (a == PUT_BACK), -1, h_o)
        success = ok & (a == HAND_OVER) & (held_before == goal_o)
        ref = np.full(m, REF_NONE)
        for act, target, wanted in ((VERIFY_TYPE, h_t, self.goal_type[sel]), (VERIFY_LOCATION, h_l, belief),
                                    (SEARCH_LOCATION, h_l, belief), (VERIFY_OBJECT, h_o, goal_o),
                                    (HAND_OVER, held_before, goal_o), (PUT_BACK, held_before, goal_o)):
            ref = np.where(ok & (a == act), self._ref(target, wanted), ref)
        self.hyp[sel, 2], self.hyp[sel, 3] = h_l, h_o
        self.opened[sel], self.belief[sel] = opened, belief
        self.last_hel[sel] = np.where(ok, a, ACKNOWLEDGE)
        self.ref[sel] = ref
        self.turn[sel] += 1

        # ELD responds (unless the task just succeeded)
        resp = ~success
        if resp.all():
            clean, perceived = self._user_turn(sel, u)
        else:
            clean, perceived = self._none_codes(m), self._none_codes(m)
            if resp.any():
                c, p = self._user_turn(rows[resp], u[resp])
                for dst, src in ((clean, c), (perceived, p)):
                    for d, s in zip(dst, src, strict=True):
                        d[resp] = s
        self._set_codes(sel, clean, perceived)
        trunc = ~success & (self.turn[sel] >= self.config.turn_limit)
        r = self.config.reward
        rewards[sel] = np.where(~ok, -r.z, np.where(success, 2 * r.r, np.where(trunc, -2 * r.r, -r.r)))
        success_out[sel], truncated_out[sel], illegal_out[sel] = success, trunc, ~ok
        self.obs[sel] = self.obs_layout.encode_batch(self._state(sel), perceived)

    # ------------------------------------------------------------------ ELD's response
    def _user_turn(self, rows: np.ndarray | slice, u: np.ndarray) -> tuple[IntentCodes, IntentCodes]:
        """Sample, realise, perceive and integrate ELD's act for `rows` (u: their uniforms)."""
        c = self.codec
        view = self._state(rows)
        feats = self.layout.encode_batch(self.last_hel[rows], view, self.provided[rows], self.prev_da[rows],
                                         self.ref[rows], self.turn[rows])
        heads = sample_heads(self.user.probs(feats), u[:, U_HEADS])
        belief = self.belief[rows]
        clean = realise_batch(heads, self.goal_type[rows], self.goal_attr[rows], belief, c, u[:, U_ELSEWHERE])
        if self.perceive is not None:
            perceived = self.perceive(clean, self._hook_rng)
        elif self.noise.active:
            perceived = self.noise.corrupt_batch(clean, u[:, U_NOISE])
        else:
            perceived = clean
        self._integrate(rows, perceived, belief, u)
        self._note_provided(rows, clean)
        self.prev_da[rows] = np.where(clean.da >= 0, clean.da, c.n_da)
        return clean, perceived

    def _integrate(self, rows: np.ndarray | slice, p: IntentCodes, belief: np.ndarray, u: np.ndarray) -> None:
        """The tracker's user-update rules (state.update_from_user) on codes, plus error injection."""
        n_a, n_l = self._n_a, self._n_l
        hyp = self.hyp[rows]
        old_t, old_l = hyp[:, 0].copy(), hyp[:, 2].copy()
        t, a, loc = hyp[:, 0], hyp[:, 1], hyp[:, 2]
        no_slot = (p.type < 0) & (p.attribute < 0) & (p.location < 0) & (p.object < 0) & (p.point < 0)
        clear = (p.da == self._reply_n) & no_slot
        last = self.last_hel[rows]
        t = np.where(clear & (last == VERIFY_TYPE), -1, t)
        loc = np.where(clear & (last == VERIFY_LOCATION), -1, loc)
        has_obj = p.object >= 0
        t, a = np.where(has_obj, p.object // n_a, t), np.where(has_obj, p.object % n_a, a)
        pt_loc = (p.point >= 0) & (p.point < n_l)
        pt_obj = p.point >= n_l
        loc = np.where(pt_loc, p.point, loc)
        t, a = np.where(pt_obj, (p.point - n_l) // n_a, t), np.where(pt_obj, (p.point - n_l) % n_a, a)
        t = np.where(p.type >= 0, p.type, t)
        a = np.where(p.attribute >= 0, p.attribute, a)
        loc = np.where(p.location >= 0, p.location, loc)
        if self.injector.rate > 0:
            gt = self.goal_type[rows]
            cand_t = np.arange(self.codec.n_types)[None, :] != gt[:, None]
            _, t, _ = self.injector.inject_batch(old_t, t, gt, cand_t, u[:, U_INJ_TYPE], u[:, U_INJ_TYPE_CHOICE])
            cand_l = np.arange(n_l)[None, :] != belief[:, None]
            _, loc, _ = self.injector.inject_batch(old_l, loc, belief, cand_l, u[:, U_INJ_LOC],
                                                   u[:, U_INJ_LOC_CHOICE])
        hyp[:, 0], hyp[:, 1], hyp[:, 2] = t, a, loc
        self.hyp[rows] = hyp

    def _note_provided(self, rows: np.ndarray | slice, c: IntentCodes) -> None:
        n_l = self._n_l
        pt_obj = c.point >= n_l
        pt_loc = (c.point >= 0) & (c.point < n_l)
        prov = self.provided[rows]
        prov[:, 0] |= (c.type >= 0) | (c.object >= 0) | pt_obj
        prov[:, 1] |= (c.attribute >= 0) | (c.object >= 0) | pt_obj
        prov[:, 2] |= (c.location >= 0) | pt_loc
        self.provided[rows] = prov

    # ------------------------------------------------------------------ outputs
    @staticmethod
    def _mask(state: np.ndarray) -> np.ndarray:
        """[n, 9] int8 action masks for states [n, 3]."""
        return _MASK_TABLE[state[:, 0] * 9 + state[:, 1] * 3 + state[:, 2]]

    def _info(self, success: np.ndarray, illegal: np.ndarray, state: np.ndarray) -> dict:
        """What happened in the step (before any autoreset); `action_mask` and `active` are
        added for the returned observations."""
        return {"state": state, "clean": IntentCodes(*(x.copy() for x in self._clean)),
                "perceived": IntentCodes(*(x.copy() for x in self._perceived)),
                "hypotheses": self.hyp.copy(), "belief": self.belief.copy(), "goal_obj": self.goal_obj.copy(),
                "success": success.copy(), "illegal": illegal.copy(), "turn": self.turn.copy()}


if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="corpus_tools.env.find_task:FindTaskEnv")
