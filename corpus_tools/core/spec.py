"""The interaction manager's vocabulary: state values, HEL actions, intents and reward.

docs/ARCHITECTURE.md ("The interaction manager") fixes these: the IM state is three variables
O_T, L, O, each UNKNOWN / MATCH / MISMATCH (HEL has no evidence / the user provided or confirmed
the value HEL holds / the user rejected or corrected it); HEL acts with (dialogue act, physical
action) pairs; the reward is the paper's, with preconditions enforced by a penalty.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from enum import IntEnum
from typing import NamedTuple

import numpy as np

from corpus_tools.core.config import Inventory


class Var(IntEnum):
    """Value of one state variable."""

    UNKNOWN = 0
    MATCH = 1
    MISMATCH = 2


STATE_VARS = ("O_T", "L", "O")


@dataclass(frozen=True)
class HelAction:
    name: str
    da: str
    physical: str | None  # an H-O action or "point"; None for speech only
    doc: str


#: The documented HEL action list (index = the Discrete action id of FindTaskEnv).
HEL_ACTIONS: tuple[HelAction, ...] = (
    HelAction("ask_object", "query-w", None, "ask what ELD is looking for (type/attribute)"),
    HelAction("ask_location", "query-w", None, "ask where the object is"),
    HelAction("verify_type", "check", None, "verify O_T: 'a cup, right?'"),
    HelAction("verify_location", "check", "point", "verify L: 'in the drawer?' while pointing at it"),
    HelAction("search_location", "explain", "open",
              "open the hypothesised location (or the next unexplored one when L is UNKNOWN)"),
    HelAction("verify_object", "query-yn", "show",
              "verify O: take out the best-matching object at L and show it: 'this one?'"),
    HelAction("hand_over", "acknowledge", "hand-over", "hand the object in hand to ELD"),
    HelAction("put_back", "explain", "put-back", "put the object in hand back (O -> UNKNOWN)"),
    HelAction("acknowledge", "acknowledge", None, "acknowledge without acting ('okay')"),
)
ACTION_NAMES = tuple(a.name for a in HEL_ACTIONS)
ACTION_ID = {a.name: i for i, a in enumerate(HEL_ACTIONS)}
N_ACTIONS = len(HEL_ACTIONS)


def legal(action: int, o_t: int, loc: int, obj: int) -> bool:
    """Preconditions (paper): O_T verified only once provided, L only once provided,
    O only once both O_T and L are available. Extension: handing over or putting
    back needs an object in hand (O != UNKNOWN)."""
    name = ACTION_NAMES[action]
    if name == "verify_type":
        return o_t != Var.UNKNOWN
    if name == "verify_location":
        return loc != Var.UNKNOWN
    if name == "verify_object":
        return o_t != Var.UNKNOWN and loc != Var.UNKNOWN
    if name in ("hand_over", "put_back"):
        return obj != Var.UNKNOWN
    return True


#: Inner edges of the confidence buckets of perception: train-da's calibration table and the
#: observation's confidence block ([0, .5), [.5, .7), [.7, .9), [.9, 1]).
CONFIDENCE_EDGES = (0.5, 0.7, 0.9)


def confidence_buckets(confidence: np.ndarray | float, edges: tuple[float, ...] = CONFIDENCE_EDGES) -> np.ndarray:
    """The bucket index of each probability: the number of inner `edges` at or below it."""
    return np.searchsorted(np.asarray(edges), confidence, side="right")


@dataclass(frozen=True)
class RewardConfig:
    """The paper's reward: -r per action, +2r on success, -2r at M turns unsuccessful, -Z if illegal."""

    r: float = 1.0
    z: float = 50.0
    max_turns: int = 20  # M


def reward(cfg: RewardConfig, *, success: bool | np.ndarray, reached_m: bool | np.ndarray,
           illegal: bool | np.ndarray) -> float | np.ndarray:
    """The paper's reward; scalars give a float, boolean arrays an array (one implementation
    for the single and the batched environment)."""
    value = np.where(illegal, -cfg.z, np.where(success, 2 * cfg.r, np.where(reached_m, -2 * cfg.r, -cfg.r)))
    return float(value) if value.ndim == 0 else value


@dataclass(frozen=True)
class Intent:
    """A multimodal user act: what the simulator means (clean) or what perception saw (perceived)."""

    da: str | None = None
    type: str | None = None
    attribute: str | None = None
    location: str | None = None
    object: str | None = None
    point_target: str | None = None
    ho_action: str | None = None

    def to_dict(self) -> dict[str, str | None]:
        return asdict(self)


def other_index(k_of: float, n_values: int, excluded: int) -> int:
    """The floor(u*(n-1))-th value of 0..n-1 other than `excluded` (uniform choice)."""
    k = int(k_of * (n_values - 1))
    return k + (k >= excluded)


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


class Heard(NamedTuple):
    """What a perceive hook may return instead of bare codes: the perceived acts and perception's own
    calibrated probability [n] that each is right (NaN: none; the env then draws a bucket)."""

    codes: IntentCodes
    confidence: np.ndarray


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
