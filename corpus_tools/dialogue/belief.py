"""HEL's belief state (O_T, L, O): the one implementation of the IM update rules.

A deployed robot never knows the user's goal, so the IM state is HEL's *belief*, computed only
from what HEL perceived and what it did. The rule table, HEL's own actions (`hel_update`), the
error module (`inject`) and the oracle comparison (`true_state`, never for a deployed policy):
docs/ARCHITECTURE.md, "The interaction manager". Every function works on batches of numpy
arrays; `BeliefTracker` is the batch-of-one view the corpus replay and `chat` use.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from corpus_tools.core.config import Inventory
from corpus_tools.core.spec import ACTION_ID, Intent, IntentCodec, IntentCodes, Var

ASK_OBJECT = ACTION_ID["ask_object"]
ASK_LOCATION = ACTION_ID["ask_location"]
VERIFY_TYPE = ACTION_ID["verify_type"]
VERIFY_LOCATION = ACTION_ID["verify_location"]
SEARCH_LOCATION = ACTION_ID["search_location"]
VERIFY_OBJECT = ACTION_ID["verify_object"]
HAND_OVER = ACTION_ID["hand_over"]
PUT_BACK = ACTION_ID["put_back"]
ACKNOWLEDGE = ACTION_ID["acknowledge"]

#: How HEL's last *expressed* referent relates to ELD's side (what ELD can see and hear).
REF_NONE, REF_MATCH, REF_MISMATCH = 0, 1, 2
REF_NAMES = ("none", "match", "mismatch")
#: Hypothesis columns.
H_TYPE, H_ATTR, H_LOC, H_OBJ = 0, 1, 2, 3
UNKNOWN, MATCH, MISMATCH = int(Var.UNKNOWN), int(Var.MATCH), int(Var.MISMATCH)


class Goal(NamedTuple):
    """ELD's goal: the object id, its type and attribute, and where it really lies."""

    object: str
    type: str
    attribute: str
    location: str

    @classmethod
    def from_object(cls, object_id: str, location: str, inventory: Inventory) -> Goal:
        parts = inventory.split_object(object_id)
        if parts is None:
            raise ValueError(f"{object_id!r} is not an inventory object id")
        attribute, type_ = parts
        return cls(object_id, type_, attribute, location)


class Scene(NamedTuple):
    """The world of one episode: the locations and the object ids lying at each (same order)."""

    locations: tuple[str, ...]
    objects: tuple[tuple[str, ...], ...]

    def objects_at(self, location: str) -> tuple[str, ...]:
        return self.objects[self.locations.index(location)]


class Hypotheses(NamedTuple):
    """HEL's hypotheses as names; None = none (`object` is the object in hand)."""

    type: str | None = None
    attribute: str | None = None
    location: str | None = None
    object: str | None = None


class Dims(NamedTuple):
    """Code ranges of an inventory and the DA codes the rules look for (-2 = not in the inventory)."""

    n_attr: int
    n_loc: int
    reply_y: int
    reply_n: int

    @classmethod
    def of(cls, inventory: Inventory) -> Dims:
        tags = inventory.da_tags
        return cls(len(inventory.attributes), len(inventory.locations),
                   tags.index("reply-y") if "reply-y" in tags else -2,
                   tags.index("reply-n") if "reply-n" in tags else -2)


def state_keys(state: np.ndarray) -> np.ndarray:
    """The key O_T * 9 + L * 3 + O in [0, 27) of each belief state [n, 3] (tables indexed by state)."""
    return state[:, 0] * 9 + state[:, 1] * 3 + state[:, 2]


def initial(b: int) -> tuple[np.ndarray, np.ndarray]:
    """(state [b, 3] all UNKNOWN, hypotheses [b, 4] all none)."""
    return np.zeros((b, 3), np.int64), np.full((b, 4), -1, np.int64)


def provided_values(p: IntentCodes, d: Dims) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(type, attribute, location) codes an act provides, -1 where it provides none."""
    at_object = p.point >= d.n_loc
    obj = np.where(at_object, p.point - d.n_loc, p.object)
    obj_t = obj // d.n_attr  # -1 // n = -1: no object gives no type
    t = np.where(p.type >= 0, p.type, obj_t)
    a = np.where(p.attribute >= 0, p.attribute, np.where(obj >= 0, obj - obj_t * d.n_attr, -1))
    loc = np.where(p.location >= 0, p.location, np.where(at_object, -1, p.point))
    return t, a, loc


def user_update(state: np.ndarray, hyp: np.ndarray, last_hel: np.ndarray, p: IntentCodes,
                d: Dims, given: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """Belief and hypotheses after the perceived user act `p` (the rule table of the module
    docstring); `last_hel` is HEL's previous action id (anything else, e.g. 9, for none);
    `given` is `provided_values(p, d)` when the caller has it already."""
    new_t, new_a, new_l = provided_values(p, d) if given is None else given
    gave_t, gave_a, gave_l = new_t >= 0, new_a >= 0, new_l >= 0
    held = hyp[:, H_OBJ]
    holding = held >= 0
    held_t = held // d.n_attr
    contra = holding & ((gave_t & (new_t != held_t)) | (gave_a & (new_a != held - held_t * d.n_attr)))
    new_hyp = np.empty_like(hyp)
    new_hyp[:, H_TYPE] = np.where(gave_t, new_t, hyp[:, H_TYPE])
    new_hyp[:, H_ATTR] = np.where(gave_a, new_a, hyp[:, H_ATTR])
    new_hyp[:, H_LOC] = np.where(gave_l, new_l, hyp[:, H_LOC])
    new_hyp[:, H_OBJ] = held
    yes, no = p.da == d.reply_y, p.da == d.reply_n
    after_vt = last_hel == VERIFY_TYPE
    after_l = (last_hel == VERIFY_LOCATION) | (last_hel == SEARCH_LOCATION)
    after_vo = last_hel == VERIFY_OBJECT
    new_state = np.empty_like(state)
    new_state[:, 0] = np.where(gave_t | (after_vt & yes), MATCH, np.where(after_vt & no, MISMATCH, state[:, 0]))
    new_state[:, 1] = np.where(gave_l | (after_l & yes), MATCH, np.where(after_l & no, MISMATCH, state[:, 1]))
    rejected = contra | (no & (after_vo | (last_hel == HAND_OVER)))
    confirmed = after_vo & yes
    # O: MISMATCH if rejected, else MATCH if confirmed, else as it was; UNKNOWN with nothing in hand
    s_o = np.where(rejected, MISMATCH, np.where(confirmed, MATCH, state[:, 2]))
    new_state[:, 2] = np.where(holding, s_o, UNKNOWN)
    return new_state, new_hyp


def hel_update(state: np.ndarray, hyp: np.ndarray, action: np.ndarray, search_loc: np.ndarray,
               take_obj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Belief and hypotheses after HEL's own (legal) action: `search_loc` is the location a
    search opens, `take_obj` the object verify_object takes out (-1 when it shows the one in
    hand). A hand-over changes nothing here: HEL learns that ELD refused it only from ELD's
    perceived reaction (`user_update`: a "no" or a contradicting slot after it), never from the goal."""
    search = action == SEARCH_LOCATION
    take = (action == VERIFY_OBJECT) & (take_obj >= 0)
    put = action == PUT_BACK
    new_state, new_hyp = state.copy(), hyp.copy()
    keep_l = (state[:, 1] == MATCH) & (search_loc == hyp[:, H_LOC])
    new_state[:, 1] = np.where(search, np.where(keep_l, MATCH, UNKNOWN), state[:, 1])
    new_hyp[:, H_LOC] = np.where(search, search_loc, hyp[:, H_LOC])
    new_hyp[:, H_OBJ] = np.where(put, -1, np.where(take, take_obj, hyp[:, H_OBJ]))
    new_state[:, 2] = np.where(put, UNKNOWN, np.where(take, MATCH, state[:, 2]))
    return new_state, new_hyp


def inject(before: np.ndarray, after: np.ndarray, rate: float, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The error module: each variable that is MATCH in `after` but was not in `before` becomes
    MISMATCH where u [B, 3] < rate. Returns (state, injected [B, 3] bool)."""
    injected = (after == MATCH) & (before != MATCH) & (u < rate)
    return np.where(injected, MISMATCH, after), injected


def true_state(hyp: np.ndarray, goal_type: np.ndarray, believed_loc: np.ndarray,
               goal_obj: np.ndarray) -> np.ndarray:
    """The oracle state [B, 3]: each hypothesis against ELD's goal type, believed location and
    goal object (UNKNOWN where HEL has none)."""
    out = np.empty((len(hyp), 3), np.int64)
    for i, (col, target) in enumerate(((H_TYPE, goal_type), (H_LOC, believed_loc), (H_OBJ, goal_obj))):
        v = hyp[:, col]
        out[:, i] = (v >= 0) * (1 + (v != target))
    return out


def referent_values(action: int, inventory: Inventory) -> tuple[str, ...]:
    """The names a HEL action's referent code indexes: types (verify_type), locations (verify /
    search_location), objects (verify_object, hand_over, put_back); () for the other actions."""
    if action == VERIFY_TYPE:
        return tuple(inventory.types)
    if action in (VERIFY_LOCATION, SEARCH_LOCATION):
        return tuple(inventory.locations)
    if action in (VERIFY_OBJECT, HAND_OVER, PUT_BACK):
        return tuple(inventory.objects)
    return ()


def referent_match(action: np.ndarray, target: np.ndarray, goal_type: np.ndarray, believed_loc: np.ndarray,
                   goal_obj: np.ndarray) -> np.ndarray:
    """REF_* codes of the referent HEL's action expressed (`target`: a type code for
    verify_type, a location code for verify / search_location, an object code for
    verify_object / hand_over / put_back; -1 none) against ELD's goal or believed location."""
    wanted = np.where(action == VERIFY_TYPE, goal_type,
                      np.where((action == VERIFY_LOCATION) | (action == SEARCH_LOCATION), believed_loc, goal_obj))
    return np.where(target < 0, REF_NONE, np.where(target == wanted, REF_MATCH, REF_MISMATCH))


class BeliefTracker:
    """One dialogue's belief with names instead of codes (the corpus replay and `chat`).

    The same rules as the environments (this class only converts): `observe_user` takes a
    perceived Intent, `observe_hel` HEL's action and its target (the location opened or the
    object shown; defaults to HEL's own hypothesis).
    """

    def __init__(self, inventory: Inventory | None = None) -> None:
        self.inventory = inv = inventory or Inventory()
        self.codec = IntentCodec(inv)
        self.dims = Dims.of(inv)
        self._state, self._hyp = initial(1)
        self.last_hel: int | None = None
        self.last_target: str | None = None

    @property
    def state(self) -> tuple[Var, Var, Var]:
        return tuple(Var(int(v)) for v in self._state[0])  # type: ignore[return-value]

    @property
    def hyp_codes(self) -> tuple[int, int, int, int]:
        """The hypotheses as codes (type, attribute, location, object in hand; -1 none)."""
        return tuple(int(v) for v in self._hyp[0])  # type: ignore[return-value]

    @property
    def hyp(self) -> Hypotheses:
        inv = self.inventory
        t, a, loc, obj = self.hyp_codes
        return Hypotheses(inv.types[t] if t >= 0 else None, inv.attributes[a] if a >= 0 else None,
                          inv.locations[loc] if loc >= 0 else None, inv.objects[obj] if obj >= 0 else None)

    def observe_user(self, intent: Intent) -> None:
        codes = self.codec.encode_many([intent])
        last = np.array([-1 if self.last_hel is None else self.last_hel])
        self._state, self._hyp = user_update(self._state, self._hyp, last, codes, self.dims)

    def observe_hel(self, action: int, target: str | None = None) -> None:
        """HEL's action; `target` is what it opened or showed (default: HEL's own hypothesis).
        Showing another object than the one in hand puts that one back first."""
        inv = self.inventory
        hyp = self.hyp
        if action == VERIFY_OBJECT and hyp.object is not None and target not in (None, hyp.object):
            self._apply(PUT_BACK, -1, -1)
            hyp = self.hyp
        if target is None:
            target = {SEARCH_LOCATION: hyp.location or inv.locations[0], VERIFY_OBJECT: hyp.object,
                      HAND_OVER: hyp.object, PUT_BACK: hyp.object, VERIFY_TYPE: hyp.type,
                      VERIFY_LOCATION: hyp.location}.get(action)
        loc = inv.locations.index(target) if action == SEARCH_LOCATION and target in inv.locations else -1
        take = -1
        if action == VERIFY_OBJECT and hyp.object is None:
            if target not in inv.objects:
                action = ACKNOWLEDGE  # nothing to take out: a show without an object is only words
            else:
                take = inv.objects.index(target)
        self._apply(action, loc, take)
        self.last_hel, self.last_target = action, target

    def _apply(self, action: int, loc: int, take: int) -> None:
        self._state, self._hyp = hel_update(self._state, self._hyp, np.array([action]), np.array([loc]),
                                            np.array([take]))
