"""The user-model interface: ELD's context as a feature vector, ELD's act as four output heads.

The environment asks a `UserPolicy` for head probabilities on a batch of
context vectors, samples the heads and `realise`s them into a clean Intent.
The corpus replay writes the same context vectors and head targets, so a
behaviour-cloned simulator fit on the replay is a drop-in `UserPolicy`.

Context features (`FeatureLayout`, default inventory: 44 floats, one-hot blocks):

    [0:10)   hel_last   HEL's last action id 0..8 (an illegal action counts as acknowledge), 9 = none (start)
    [10:19)  state      IM state from ELD's side: O_T, L, O, each (unknown, match, mismatch)
    [19:22)  provided   ELD has already given: type, attribute, location (speech or pointing)
    [22:35)  prev_da    ELD's previous dialogue act: the 12 inventory tags, 12 = none (silence / start)
    [35:38)  ref        HEL's last referent (type / location / object) vs ELD's goal: none, match, mismatch
    [38:44)  turn       turn index bucket: 0, 1, 2, 3-4, 5-7, 8+

Heads (`USER_HEADS`): `da` (tags + none = silence), `slots` (three Bernoullis:
provides type / attribute / location), `point` (none / at ELD's believed
location / at the goal object / elsewhere), `ho` (none + the H-O actions).
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import accumulate
from typing import NamedTuple, Protocol

import numpy as np

from corpus_tools.config import Inventory
from corpus_tools.spec import ACTION_NAMES, N_ACTIONS, STATE_VARS, Intent, Var
from corpus_tools.state import REF_NAMES, Goal, Scene

SLOT_NAMES = ("type", "attribute", "location")
POINT_NONE, POINT_BELIEF, POINT_GOAL, POINT_ELSEWHERE = 0, 1, 2, 3
POINT_CLASSES = ("none", "belief", "goal", "elsewhere")
HEL_NONE = N_ACTIONS  # "no HEL action yet" in the hel_last block
TURN_EDGES = (1, 2, 3, 5, 8)
TURN_BUCKETS = ("0", "1", "2", "3-4", "5-7", "8+")
_TURN_LOOKUP = np.array([sum(t >= e for e in TURN_EDGES) for t in range(TURN_EDGES[-1] + 1)])


def turn_bucket(turn: int) -> int:
    return int(_TURN_LOOKUP[min(turn, TURN_EDGES[-1])])


def user_heads(inventory: Inventory) -> dict[str, tuple[str, ...]]:
    """Labels of every output head for an inventory (categorical heads; `slots` = 3 Bernoullis)."""
    return {"da": tuple(inventory.da_tags) + ("none",), "slots": SLOT_NAMES,
            "point": POINT_CLASSES, "ho": ("none",) + tuple(inventory.ho_actions)}


USER_HEADS = user_heads(Inventory())


def block_slices(sizes: dict[str, int]) -> tuple[dict[str, slice], int]:
    """Consecutive slices of a flat vector made of named blocks, and the vector's length."""
    slices: dict[str, slice] = {}
    start = 0
    for name, size in sizes.items():
        slices[name] = slice(start, start + size)
        start += size
    return slices, start


class FeatureLayout:
    """Fixed encoding of ELD's context; block offsets follow the module docstring."""

    def __init__(self, inventory: Inventory | None = None) -> None:
        self.inventory = inventory or Inventory()
        self.n_da = len(self.inventory.da_tags)
        self.da_index = {t: i for i, t in enumerate(self.inventory.da_tags)}
        sizes = {"hel_last": N_ACTIONS + 1, "state": 9, "provided": 3, "prev_da": self.n_da + 1,
                 "ref": 3, "turn": len(TURN_BUCKETS)}
        self.slices, self.size = block_slices(sizes)
        self.names = (tuple(f"hel_last={a}" for a in ACTION_NAMES + ("none",))
                      + tuple(f"state.{v}={x.name.lower()}" for v in STATE_VARS for x in Var)
                      + tuple(f"provided.{s}" for s in SLOT_NAMES)
                      + tuple(f"prev_da={t}" for t in self.inventory.da_tags + ("none",))
                      + tuple(f"ref={r}" for r in REF_NAMES)
                      + tuple(f"turn={b}" for b in TURN_BUCKETS))

    def active(self, hel_last: int | None, view: tuple[int, int, int], provided: tuple[bool, bool, bool],
               prev_da: str | None, ref: int, turn: int) -> list[int]:
        """Indices of the features that are 1 (everything else is 0)."""
        s = self.slices
        idx = [s["hel_last"].start + (HEL_NONE if hel_last is None else hel_last),
               s["state"].start + int(view[0]), s["state"].start + 3 + int(view[1]),
               s["state"].start + 6 + int(view[2]),
               s["prev_da"].start + (self.n_da if prev_da is None else self.da_index[prev_da]),
               s["ref"].start + ref, s["turn"].start + turn_bucket(turn)]
        idx.extend(s["provided"].start + i for i in range(3) if provided[i])
        return idx

    def encode(self, hel_last: int | None, view: tuple[int, int, int], provided: tuple[bool, bool, bool],
               prev_da: str | None, ref: int, turn: int) -> np.ndarray:
        out = np.zeros(self.size, np.float32)
        out[self.active(hel_last, view, provided, prev_da, ref, turn)] = 1.0
        return out

    def encode_batch(self, hel_last: np.ndarray, view: np.ndarray, provided: np.ndarray,
                     prev_da: np.ndarray, ref: np.ndarray, turn: np.ndarray) -> np.ndarray:
        """Batched encode. hel_last in 0..9 (9 = none), view [B,3] Var codes, provided [B,3] bool,
        prev_da in 0..n_da (n_da = none), ref REF_* codes, turn indices."""
        b = len(hel_last)
        out = np.zeros((b, self.size), np.float32)
        rows = np.arange(b)
        s = self.slices
        out[rows, s["hel_last"].start + hel_last] = 1.0
        for i in range(3):
            out[rows, s["state"].start + 3 * i + view[:, i]] = 1.0
        out[:, s["provided"]] = provided
        out[rows, s["prev_da"].start + prev_da] = 1.0
        out[rows, s["ref"].start + ref] = 1.0
        out[rows, s["turn"].start + _TURN_LOOKUP[np.minimum(turn, TURN_EDGES[-1])]] = 1.0
        return out

    def decode_batch(self, features: np.ndarray) -> dict[str, np.ndarray]:
        """Block-wise argmax back to codes (what `encode_batch` took)."""
        s = self.slices
        st = features[:, s["state"]].reshape(-1, 3, 3)
        return {"hel_last": features[:, s["hel_last"]].argmax(1), "view": st.argmax(2),
                "provided": features[:, s["provided"]] > 0.5,
                "prev_da": features[:, s["prev_da"]].argmax(1), "ref": features[:, s["ref"]].argmax(1),
                "turn_bucket": features[:, s["turn"]].argmax(1)}


class UserPolicy(Protocol):
    """What the environment calls: head probabilities for a batch of context vectors.

    Returns {"da": [B, n_da+1], "slots": [B, 3] (Bernoulli p), "point": [B, 4], "ho": [B, n_ho+1]};
    categorical rows sum to 1.
    """

    def probs(self, features: np.ndarray) -> dict[str, np.ndarray]: ...


# --------------------------------------------------------------------------- rule-based ELD

@dataclass(frozen=True)
class Rule:
    """ELD's response distribution in one situation (HEL's last action x referent match).

    `need` gives the slot probabilities when ELD sees that HEL lacks or has that piece
    wrong, `known` when HEL already has it right. `point` = (none, belief, goal, elsewhere).
    """

    da: dict[str | None, float]
    need: tuple[float, float, float]
    known: tuple[float, float, float]
    point: tuple[float, float, float, float]


_ANSWER_YES = Rule({"reply-y": .85, "acknowledge": .08, "clarify": .04, None: .03},
                   (.3, .3, .3), (.05, .05, .05), (.94, .05, 0, .01))
#: Situations keyed by (HEL's last action or "none", referent match or "*").
RULES: dict[tuple[str, str], Rule] = {
    ("none", "*"): Rule({"instruct": .75, "explain": .1, "query-yn": .1, None: .05},
                        (.85, .6, .35), (0, 0, 0), (.9, .08, 0, .02)),
    ("ask_object", "*"): Rule({"reply-w": .8, "instruct": .1, "clarify": .05, None: .05},
                              (.95, .75, .2), (.3, .3, .1), (.95, .03, 0, .02)),
    ("ask_location", "*"): Rule({"reply-w": .8, "instruct": .1, "clarify": .05, None: .05},
                                (.2, .2, .9), (.05, .05, .4), (.6, .38, 0, .02)),
    ("verify_type", "match"): _ANSWER_YES,
    ("verify_type", "*"): Rule({"reply-n": .8, "clarify": .15, None: .05},
                               (.85, .5, .1), (.3, .2, .05), (.95, .03, 0, .02)),
    ("verify_location", "match"): _ANSWER_YES,
    ("verify_location", "*"): Rule({"reply-n": .75, "clarify": .2, None: .05},
                                   (.1, .1, .85), (.05, .05, .3), (.65, .33, 0, .02)),
    ("search_location", "match"): Rule({"acknowledge": .35, "ready": .15, "instruct": .25, None: .25},
                                       (.5, .5, .2), (.05, .1, .05), (.8, .05, .13, .02)),
    ("search_location", "*"): Rule({"reply-n": .35, "instruct": .45, "clarify": .15, None: .05},
                                   (.2, .2, .85), (.05, .05, .3), (.65, .33, 0, .02)),
    ("verify_object", "match"): Rule({"reply-y": .88, "acknowledge": .07, "ready": .02, None: .03},
                                     (.05, .05, .05), (.02, .02, .02), (.97, 0, .02, .01)),
    ("verify_object", "*"): Rule({"reply-n": .75, "clarify": .2, None: .05},
                                 (.6, .75, .6), (.2, .5, .1), (.85, .03, .1, .02)),
    ("hand_over", "*"): Rule({"reply-n": .8, "clarify": .15, None: .05},
                             (.6, .7, .5), (.2, .4, .1), (.9, .05, .03, .02)),
    ("put_back", "*"): Rule({"acknowledge": .35, "instruct": .25, "clarify": .15, "ready": .1, None: .15},
                            (.5, .5, .6), (.05, .1, .05), (.8, .18, 0, .02)),
    ("acknowledge", "*"): Rule({"clarify": .35, "instruct": .35, "acknowledge": .1, "query-w": .05, None: .15},
                               (.7, .5, .7), (.05, .05, .05), (.75, .23, 0, .02)),
}
#: ELD rarely handles things itself.
RULE_HO: dict[str | None, float] = {None: .99, "open": .005, "close": .005}


class RuleUser:
    """A hand-written, sensible ELD: answers questions, confirms or denies what HEL shows
    truthfully (against its goal and believed location), restates what HEL lacks or has
    wrong, rarely stays silent. Used in tests and as the fallback user model."""

    def __init__(self, inventory: Inventory | None = None, layout: FeatureLayout | None = None) -> None:
        self.inventory = inventory or Inventory()
        self.layout = layout or FeatureLayout(self.inventory)
        heads = user_heads(self.inventory)
        n_sit = (N_ACTIONS + 1) * 3
        self._da = np.zeros((n_sit, len(heads["da"])))
        self._slots = np.zeros((n_sit, 8, 3))  # [situation, need code, slot]
        self._point = np.zeros((n_sit, 4))
        need_bits = np.array([[(code >> i) & 1 for i in range(3)] for code in range(8)], bool)
        for hel, hel_name in enumerate(ACTION_NAMES + ("none",)):
            for ref, ref_name in enumerate(REF_NAMES):
                rule = RULES.get((hel_name, ref_name)) or RULES[(hel_name, "*")]
                s = hel * 3 + ref
                self._da[s] = _distribution(rule.da, heads["da"])
                self._slots[s] = np.where(need_bits, rule.need, rule.known)
                self._point[s] = rule.point
        self._ho = np.tile(_distribution(RULE_HO, heads["ho"], none_first=True), (n_sit, 1))

    def probs(self, features: np.ndarray) -> dict[str, np.ndarray]:
        sl = self.layout.slices
        hel = features[:, sl["hel_last"]].argmax(1)
        ref = features[:, sl["ref"]].argmax(1)
        st = features[:, sl["state"]]
        s = hel * 3 + ref
        # ELD sees HEL lacking (or having wrong) the type, the attribute, the location
        type_ok = st[:, 3 * 0 + Var.MATCH] > 0.5
        need_attr = ~type_ok | (st[:, 3 * 2 + Var.MISMATCH] > 0.5)
        need_loc = st[:, 3 * 1 + Var.MATCH] < 0.5
        code = (~type_ok).astype(np.int64) + 2 * need_attr + 4 * need_loc
        return {"da": self._da[s], "slots": self._slots[s, code], "point": self._point[s], "ho": self._ho[s]}


def _distribution(weights: dict[str | None, float], labels: tuple[str, ...], none_first: bool = False) -> np.ndarray:
    """Weights by label name (None = the head's "none") as a normalised vector over `labels`."""
    out = np.zeros(len(labels))
    none_idx = 0 if none_first else len(labels) - 1
    for name, w in weights.items():
        if name is None:
            out[none_idx] += w
        elif name in labels:
            out[labels.index(name)] += w
    if out.sum() == 0:
        out[none_idx] = 1.0
    return out / out.sum()


# --------------------------------------------------------------------------- sampling and realisation

#: Columns of the uniforms `sample_heads` consumes, in order.
HEAD_UNIFORMS = ("da", "slot_type", "slot_attribute", "slot_location", "point", "ho")


def _categorical(p: np.ndarray, u: np.ndarray) -> np.ndarray:
    cum = np.cumsum(p, axis=1)
    idx = (cum <= (u * cum[:, -1])[:, None]).sum(axis=1)
    return np.minimum(idx, p.shape[1] - 1)


def sample_heads(probs: dict[str, np.ndarray], u: np.ndarray) -> dict[str, np.ndarray]:
    """Inverse-CDF sampling of every head from uniforms u [B, 6] (columns HEAD_UNIFORMS);
    the same uniforms give the same samples whatever the batch size."""
    return {"da": _categorical(probs["da"], u[:, 0]), "slots": u[:, 1:4] < probs["slots"],
            "point": _categorical(probs["point"], u[:, 4]), "ho": _categorical(probs["ho"], u[:, 5])}


def _categorical_row(p: list[float], u: float) -> int:
    cum = list(accumulate(p))
    return min(bisect_right(cum, u * cum[-1]), len(p) - 1)


def sample_heads_row(probs: dict[str, np.ndarray], u: Sequence[float]) -> tuple[int, tuple[bool, bool, bool], int, int]:
    """`sample_heads` for row 0 of `probs` in plain Python (the single environment's fast path;
    sequential sums, so it draws exactly what `sample_heads` draws): (da, slots, point, ho)."""
    slots = probs["slots"][0].tolist()
    return (_categorical_row(probs["da"][0].tolist(), u[0]),
            (u[1] < slots[0], u[2] < slots[1], u[3] < slots[2]),
            _categorical_row(probs["point"][0].tolist(), u[4]), _categorical_row(probs["ho"][0].tolist(), u[5]))


def other_index(k_of: float, n_values: int, excluded: int) -> int:
    """The floor(u*(n-1))-th value of 0..n-1 other than `excluded` (uniform choice)."""
    k = int(k_of * (n_values - 1))
    return k + (k >= excluded)


def realise_u(da: int, slots: tuple[bool, bool, bool], point: int, ho: int, goal: Goal,
              believed_location: str, inventory: Inventory, u_elsewhere: float) -> Intent:
    """Clean intent from head indices: slot values from ELD's goal and believed location;
    pointing elsewhere picks another location with `u_elsewhere`. Speech slots need a DA
    (silence carries no words)."""
    tags = inventory.da_tags
    tag = tags[da] if da < len(tags) else None
    speech = tag is not None
    type_ = goal.type if speech and slots[0] else None
    attr = goal.attribute if speech and slots[1] else None
    loc = believed_location if speech and slots[2] else None
    if point == POINT_BELIEF:
        target = believed_location
    elif point == POINT_GOAL:
        target = goal.object
    elif point == POINT_ELSEWHERE:
        locs = inventory.locations
        target = locs[other_index(u_elsewhere, len(locs), locs.index(believed_location))]
    else:
        target = None
    return Intent(da=tag, type=type_, attribute=attr, location=loc,
                  object=goal.object if type_ is not None and attr is not None else None,
                  point_target=target, ho_action=inventory.ho_actions[ho - 1] if ho > 0 else None)


def realise(head_samples: dict, goal: Goal, believed_location: str, scene: Scene,
            rng: np.random.Generator, inventory: Inventory | None = None) -> Intent:
    """Turn one sample of the heads ({"da": int, "slots": 3 bools, "point": int, "ho": int})
    into a clean Intent. Pointing "elsewhere" goes to another of the scene's locations
    (which must be the inventory's)."""
    inv = inventory or Inventory()
    if tuple(scene.locations) != tuple(inv.locations):
        raise ValueError("scene locations differ from the inventory's")
    slots = tuple(bool(x) for x in np.asarray(head_samples["slots"]).reshape(-1)[:3])
    return realise_u(int(head_samples["da"]), slots, int(head_samples["point"]),
                     int(head_samples["ho"]), goal, believed_location, inv, float(rng.random()))


# --------------------------------------------------------------------------- intents as integer codes

class IntentCodes(NamedTuple):
    """A batch of intents as int64 arrays; -1 = absent. `object` indexes inventory.objects;
    `point` is a location index, or n_locations + an object index."""

    da: np.ndarray
    type: np.ndarray
    attribute: np.ndarray
    location: np.ndarray
    object: np.ndarray
    point: np.ndarray
    ho: np.ndarray


class IntentCodec:
    """Intent <-> integer codes for an inventory (what the batched environment and noise use)."""

    def __init__(self, inventory: Inventory | None = None) -> None:
        inv = self.inventory = inventory or Inventory()
        self.n_da, self.n_types, self.n_attrs = len(inv.da_tags), len(inv.types), len(inv.attributes)
        self.n_locs, self.n_objects = len(inv.locations), len(inv.objects)
        self._index = {name: {v: i for i, v in enumerate(vals)} for name, vals in (
            ("da", inv.da_tags), ("type", inv.types), ("attribute", inv.attributes),
            ("location", inv.locations), ("object", inv.objects), ("ho", inv.ho_actions))}
        self._point = {**self._index["location"],
                       **{o: self.n_locs + i for i, o in enumerate(inv.objects)}}
        self._point_names = tuple(inv.locations) + tuple(inv.objects)

    def object_code(self, type_code: np.ndarray, attr_code: np.ndarray) -> np.ndarray:
        """Object index of (type, attribute) codes; inventory.objects runs types-major."""
        return type_code * self.n_attrs + attr_code

    def encode(self, intent: Intent) -> tuple[int, ...]:
        ix = self._index

        def code(table: dict[str, int], value: str | None) -> int:
            return -1 if value is None else table[value]

        return (code(ix["da"], intent.da), code(ix["type"], intent.type),
                code(ix["attribute"], intent.attribute), code(ix["location"], intent.location),
                code(ix["object"], intent.object), code(self._point, intent.point_target),
                code(ix["ho"], intent.ho_action))

    def decode(self, codes: tuple[int, ...]) -> Intent:
        inv = self.inventory
        da, t, a, loc, obj, point, ho = (int(c) for c in codes)
        return Intent(da=inv.da_tags[da] if da >= 0 else None, type=inv.types[t] if t >= 0 else None,
                      attribute=inv.attributes[a] if a >= 0 else None,
                      location=inv.locations[loc] if loc >= 0 else None,
                      object=inv.objects[obj] if obj >= 0 else None,
                      point_target=self._point_names[point] if point >= 0 else None,
                      ho_action=inv.ho_actions[ho] if ho >= 0 else None)

    def encode_many(self, intents: list[Intent]) -> IntentCodes:
        arr = np.array([self.encode(i) for i in intents], dtype=np.int64).reshape(-1, 7)
        return IntentCodes(*(arr[:, j].copy() for j in range(7)))

    def decode_many(self, codes: IntentCodes) -> list[Intent]:
        return [self.decode(row) for row in zip(*codes, strict=True)]


def realise_batch(heads: dict[str, np.ndarray], goal_type: np.ndarray, goal_attr: np.ndarray,
                  belief: np.ndarray, codec: IntentCodec, u_elsewhere: np.ndarray) -> IntentCodes:
    """Vectorised `realise_u` on codes (same choices for the same uniforms)."""
    da = np.where(heads["da"] < codec.n_da, heads["da"], -1)
    speech = da >= 0
    slots = heads["slots"] & speech[:, None]
    t = np.where(slots[:, 0], goal_type, -1)
    a = np.where(slots[:, 1], goal_attr, -1)
    loc = np.where(slots[:, 2], belief, -1)
    obj = np.where((t >= 0) & (a >= 0), codec.object_code(goal_type, goal_attr), -1)
    k = (u_elsewhere * (codec.n_locs - 1)).astype(np.int64)
    elsewhere = k + (k >= belief)
    pc = heads["point"]
    point = np.select([pc == POINT_BELIEF, pc == POINT_GOAL, pc == POINT_ELSEWHERE],
                      [belief, codec.n_locs + codec.object_code(goal_type, goal_attr), elsewhere], -1)
    return IntentCodes(da, t, a, loc, obj, point, heads["ho"] - 1)


def point_class(point_target: str | None, goal: Goal, believed_location: str | None) -> int:
    """POINT_* class of a pointing target relative to ELD's goal and belief."""
    if point_target is None:
        return POINT_NONE
    if point_target == believed_location:
        return POINT_BELIEF
    if point_target == goal.object:
        return POINT_GOAL
    return POINT_ELSEWHERE

