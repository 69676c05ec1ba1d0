"""Fixed vector encodings shared by the corpus replay, the simulator and the env.

`FeatureLayout` is ELD's context (what the user model conditions on: only what ELD can know),
`ObservationLayout` is HEL's observation (what the policy sees; `ObsCodec` decodes it into the
integer key codes the rule and expert policies key on); both are named one-hot blocks
(`block_slices`). Block sizes in order, default inventory: context hel_last 10, provided 3,
prev_da 13, ref 3, turn 6 (35 floats); observation state 9, da 13, slots 3, point 3, ho 7, memory 8,
confidence 4 (47).
Offsets and meanings: docs/ARCHITECTURE.md, "Encodings".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from corpus_tools.core.config import Inventory
from corpus_tools.core.errors import InputError
from corpus_tools.core.spec import (
    ACTION_NAMES,
    N_ACTIONS,
    Intent,
    IntentCodes,
    Var,
)
from corpus_tools.dialogue.belief import REF_NAMES, Goal, state_keys

SLOT_NAMES = ("type", "attribute", "location")


POINT_NONE, POINT_BELIEF, POINT_GOAL, POINT_ELSEWHERE = 0, 1, 2, 3


POINT_CLASSES = ("none", "belief", "goal", "elsewhere")


HEL_NONE = N_ACTIONS  # "no HEL action yet" in the hel_last block


TURN_EDGES = (1, 2, 3, 5, 8)


TURN_BUCKETS = ("0", "1", "2", "3-4", "5-7", "8+")


_TURN_LOOKUP = np.array([sum(t >= e for e in TURN_EDGES) for t in range(TURN_EDGES[-1] + 1)])


#: The first turn index of each bucket (a representative turn).
TURN_FIRST = (0,) + TURN_EDGES


def turn_bucket(turn: int) -> int:
    return int(_TURN_LOOKUP[min(turn, TURN_EDGES[-1])])


def turn_buckets(turn: np.ndarray) -> np.ndarray:
    """Vectorised `turn_bucket`."""
    return _TURN_LOOKUP[np.minimum(turn, TURN_EDGES[-1])]


def user_heads(inventory: Inventory) -> dict[str, tuple[str, ...]]:
    """Labels of every target head for an inventory (`slots`: which of the three slots are said; the
    simulator models slots and pointing jointly, given the DA: `usermodel.UserPolicy`)."""
    return {"da": tuple(inventory.da_tags) + ("none",), "slots": SLOT_NAMES,
            "point": POINT_CLASSES, "ho": ("none",) + tuple(inventory.ho_actions)}


USER_HEADS = user_heads(Inventory())
#: ELD's DA tags that answer a question or a verification of HEL's (none is asked before HEL acts).
ANSWER_DAS = ("reply-y", "reply-n", "reply-w")


def block_slices(sizes: dict[str, int]) -> tuple[dict[str, slice], int]:
    """Consecutive slices of a flat vector made of named blocks, and the vector's length."""
    slices: dict[str, slice] = {}
    start = 0
    for name, size in sizes.items():
        slices[name] = slice(start, start + size)
        start += size
    return slices, start


class FeatureLayout:
    """Fixed encoding of ELD's context; block offsets follow docs/ARCHITECTURE.md, "Encodings"."""

    def __init__(self, inventory: Inventory | None = None) -> None:
        self.inventory = inventory or Inventory()
        self.n_da = len(self.inventory.da_tags)
        self.da_index = {t: i for i, t in enumerate(self.inventory.da_tags)}
        sizes = {"hel_last": N_ACTIONS + 1, "provided": 3, "prev_da": self.n_da + 1,
                 "ref": 3, "turn": len(TURN_BUCKETS)}
        self.slices, self.size = block_slices(sizes)
        self.names = (tuple(f"hel_last={a}" for a in ACTION_NAMES + ("none",))
                      + tuple(f"provided.{s}" for s in SLOT_NAMES)
                      + tuple(f"prev_da={t}" for t in self.inventory.da_tags + ("none",))
                      + tuple(f"ref={r}" for r in REF_NAMES)
                      + tuple(f"turn={b}" for b in TURN_BUCKETS))

    def active(self, hel_last: int | None, provided: tuple[bool, bool, bool] | list[bool],
               prev_da: str | None, ref: int, turn: int) -> list[int]:
        """Indices of the features that are 1 (everything else is 0)."""
        s = self.slices
        idx = [s["hel_last"].start + (HEL_NONE if hel_last is None else hel_last),
               s["prev_da"].start + (self.n_da if prev_da is None else self.da_index[prev_da]),
               s["ref"].start + ref, s["turn"].start + turn_bucket(turn)]
        idx.extend(s["provided"].start + i for i in range(3) if provided[i])
        return idx

    def encode(self, hel_last: int | None, provided: tuple[bool, bool, bool] | list[bool],
               prev_da: str | None, ref: int, turn: int) -> np.ndarray:
        out = np.zeros(self.size, np.float32)
        out[self.active(hel_last, provided, prev_da, ref, turn)] = 1.0
        return out

    def encode_batch(self, hel_last: np.ndarray, provided: np.ndarray,
                     prev_da: np.ndarray, ref: np.ndarray, turn: np.ndarray) -> np.ndarray:
        """Batched encode. hel_last in 0..9 (9 = none), provided [B,3] bool,
        prev_da in 0..n_da (n_da = none), ref REF_* codes, turn indices."""
        b = len(hel_last)
        out = np.zeros((b, self.size), np.float32)
        rows = np.arange(b)
        s = self.slices
        out[rows, s["hel_last"].start + hel_last] = 1.0
        out[:, s["provided"]] = provided
        out[rows, s["prev_da"].start + prev_da] = 1.0
        out[rows, s["ref"].start + ref] = 1.0
        out[rows, s["turn"].start + turn_buckets(turn)] = 1.0
        return out

    @property
    def n_contexts(self) -> int:
        """How many distinct context vectors there are (the range of `context_key`)."""
        return (N_ACTIONS + 1) * 8 * (self.n_da + 1) * 3 * len(TURN_BUCKETS)

    def context_key(self, hel_last: np.ndarray, provided_bits: np.ndarray, prev_da: np.ndarray,
                    ref: np.ndarray, bucket: np.ndarray) -> np.ndarray:
        """Integer key of each context: the codes `encode_batch` takes, provided as bits (type 1,
        attribute 2, location 4) and the turn as its bucket; one key per distinct feature vector."""
        return (((hel_last * 8 + provided_bits) * (self.n_da + 1) + prev_da) * 3 + ref) * len(TURN_BUCKETS) + bucket

    def contexts(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(hel_last, provided [K, 3], prev_da, ref, turn) of every context key 0..K-1, as
        `encode_batch` takes them (turn = the first turn of the key's bucket)."""
        hel, bits, prev, ref, bucket = np.unravel_index(
            np.arange(self.n_contexts), (N_ACTIONS + 1, 8, self.n_da + 1, 3, len(TURN_BUCKETS)))
        provided = ((bits[:, None] >> np.arange(3)) & 1).astype(bool)
        return hel, provided, prev, ref, np.asarray(TURN_FIRST)[bucket]

    def decode_batch(self, features: np.ndarray) -> dict[str, np.ndarray]:
        """Block-wise argmax back to codes (what `encode_batch` took)."""
        s = self.slices
        return {"hel_last": features[:, s["hel_last"]].argmax(1),
                "provided": features[:, s["provided"]] > 0.5,
                "prev_da": features[:, s["prev_da"]].argmax(1), "ref": features[:, s["ref"]].argmax(1),
                "turn_bucket": features[:, s["turn"]].argmax(1)}


def point_class(point_target: str | None, goal: Goal, believed_location: str | None) -> int:
    """POINT_* class of a pointing target relative to ELD's goal and belief."""
    if point_target is None:
        return POINT_NONE
    if point_target == believed_location:
        return POINT_BELIEF
    if point_target == goal.object:
        return POINT_GOAL
    return POINT_ELSEWHERE


#: HEL's memory block of the observation (flags of what HEL did and saw itself, never the goal;
#: the environment fills it, `encode` leaves it zero): the hypothesised location is opened; HEL's
#: camera saw an object there that fits its type / attribute hypotheses and was not rejected; such an
#: object at another opened location; every location opened; objects rejected >= 1, >= 2; asked for
#: the location >= 1, >= 2.
MEMORY_NAMES = ("mem.opened_here", "mem.candidate_here", "mem.candidate_elsewhere", "mem.all_opened",
                "mem.rejected>=1", "mem.rejected>=2", "mem.asked_location>=1", "mem.asked_location>=2")
#: The perceived act's confidence bucket (one-hot; all zero for silence): a calibrated probability
#: of being right in the buckets of `spec.CONFIDENCE_EDGES` (train-da's).
CONFIDENCE_NAMES = ("conf<0.5", "conf<0.7", "conf<0.9", "conf>=0.9")


class ObservationLayout:
    """Offsets of the observation blocks (docs/ARCHITECTURE.md, "Encodings")."""

    def __init__(self, inventory: Inventory | None = None) -> None:
        inv = self.inventory = inventory or Inventory()
        self.n_da = len(inv.da_tags)
        sizes = {"state": 9, "da": self.n_da + 1, "slots": 3, "point": 3, "ho": len(inv.ho_actions) + 1,
                 "memory": len(MEMORY_NAMES), "confidence": len(CONFIDENCE_NAMES)}
        self.slices, self.size = block_slices(sizes)
        self.names = (tuple(f"state.{v}={x.name.lower()}" for v in ("O_T", "L", "O") for x in Var)
                      + tuple(f"da={t}" for t in inv.da_tags + ("none",))
                      + ("slot.type", "slot.attribute", "slot.location", "point.present",
                         "point.location", "point.object")
                      + tuple(f"ho={h}" for h in ("none",) + inv.ho_actions) + MEMORY_NAMES + CONFIDENCE_NAMES)
        self._da = {t: self.slices["da"].start + i for i, t in enumerate(inv.da_tags)}
        self._ho = {h: self.slices["ho"].start + 1 + i for i, h in enumerate(inv.ho_actions)}
        self._locations = frozenset(inv.locations)
        self._n_ho = len(inv.ho_actions) + 1
        self._tables = self._block_tables()

    def _block_tables(self) -> tuple[np.ndarray, np.ndarray]:
        """`encode_batch`'s lookup tables: the observation with only the state and da blocks
        set, for each (state key O_T * 9 + L * 3 + O, da + 1), and the [slots | point | ho] part
        for each (slot bits type 4 + attribute 2 + location 1, point class none / location /
        object, ho + 1); built with `encode_batch_reference`, so both give the same vectors."""
        s, n_da, n_loc = self.slices, self.n_da, len(self.inventory.locations)
        key, da = np.unravel_index(np.arange(27 * (n_da + 1)), (27, n_da + 1))
        state = np.stack([key // 9, key // 3 % 3, key % 3], axis=1)
        none = np.full(len(key), -1)
        head = self.encode_batch_reference(state, IntentCodes(da - 1, none, none, none, none, none, none))
        bits, point, ho = np.unravel_index(np.arange(8 * 3 * self._n_ho), (8, 3, self._n_ho))
        slot = [np.where(bits & b, 0, -1) for b in (4, 2, 1)]
        point_code = np.array([-1, 0, n_loc])[point]
        zero = np.zeros((len(bits), 3), np.int64)
        none = np.full(len(bits), -1)
        tail = self.encode_batch_reference(zero, IntentCodes(none, *slot, none, point_code, ho - 1))
        return head, np.ascontiguousarray(tail[:, s["slots"].start:])

    def active(self, state: tuple[int, int, int], intent: Intent) -> list[int]:
        s = self.slices
        idx = [int(state[0]), 3 + int(state[1]), 6 + int(state[2]),
               self._da[intent.da] if intent.da is not None else s["da"].stop - 1,
               self._ho[intent.ho_action] if intent.ho_action is not None else s["ho"].start]
        base = s["slots"].start
        if intent.type is not None:
            idx.append(base)
        if intent.attribute is not None:
            idx.append(base + 1)
        if intent.location is not None:
            idx.append(base + 2)
        if intent.point_target is not None:
            p = s["point"].start
            idx.append(p)
            idx.append(p + 1 if intent.point_target in self._locations else p + 2)
        return idx

    def confidence_bucket(self, obs: np.ndarray) -> np.ndarray:
        """The perception confidence bucket of each observation [B] (`CONFIDENCE_NAMES` index; -1 none)."""
        block = np.asarray(obs).reshape(-1, self.size)[:, self.slices["confidence"]]
        return np.where(block.any(1), block.argmax(1), -1)

    def encode(self, state: tuple[int, int, int], intent: Intent) -> np.ndarray:
        """Observation of an IM state and a (perceived) user act."""
        out = np.zeros(self.size, np.float32)
        out[self.active(state, intent)] = 1.0
        return out

    def encode_batch(self, state: np.ndarray, codes: IntentCodes) -> np.ndarray:
        """Observations [B, size] of states [B, 3] and perceived acts: two table lookups (the
        state and da blocks, then the slots, point and ho blocks), the vectors of `encode_batch_reference`."""
        head, tail = self._tables
        state = np.asarray(state, np.intp)  # (keys in a wide integer type whatever the input's)
        key = state_keys(state) * (self.n_da + 1) + codes.da + 1
        flags = np.empty((5, len(state)), bool)  # slot type, attribute, location; pointing; at an object
        np.greater_equal(codes.type, 0, out=flags[0])
        np.greater_equal(codes.attribute, 0, out=flags[1])
        np.greater_equal(codes.location, 0, out=flags[2])
        np.greater_equal(codes.point, 0, out=flags[3])
        np.greater_equal(codes.point, len(self.inventory.locations), out=flags[4])
        f = flags.view(np.uint8)
        tail_key = ((f[0] * 4 + f[1] * 2 + f[2]) * 3 + f[3] + f[4]).astype(np.intp) * self._n_ho + codes.ho + 1
        out = head.take(key, axis=0)
        out[:, self.size - tail.shape[1]:] = tail.take(tail_key, axis=0)
        return out

    def encode_batch_reference(self, state: np.ndarray, codes: IntentCodes) -> np.ndarray:
        """`encode_batch` written out block by block (it builds the lookup tables)."""
        n_loc = len(self.inventory.locations)
        b = len(state)
        rows = np.arange(b)
        s = self.slices
        out = np.zeros((b, self.size), np.float32)
        hot = np.stack([state[:, 0], 3 + state[:, 1], 6 + state[:, 2],
                        np.where(codes.da >= 0, s["da"].start + codes.da, s["da"].stop - 1),
                        s["ho"].start + 1 + codes.ho], axis=1)
        out[rows[:, None], hot] = 1.0
        pointing = codes.point >= 0
        out[:, s["slots"].start:s["point"].stop] = np.stack(
            [codes.type >= 0, codes.attribute >= 0, codes.location >= 0,
             pointing, pointing & (codes.point < n_loc), codes.point >= n_loc], axis=1)
        return out


OBSERVATION_LAYOUT = ObservationLayout()


# --------------------------------------------------------------------------- decoding observations

#: pointing classes of a decoded observation: none, at a location, at an object
OBS_POINT_CLASSES = ("none", "location", "object")


@dataclass(frozen=True)
class ObsFields:
    """An observation batch decoded into codes (what the rule and expert policies key on).

    state [B, 3] Var codes; da 0..n_da (n_da = none / silence); slots [B, 3] bool (type,
    attribute, location spoken); point 0 none / 1 at a location / 2 at an object; ho 0 none,
    else 1 + index into inventory.ho_actions.
    """

    state: np.ndarray
    da: np.ndarray
    slots: np.ndarray
    point: np.ndarray
    ho: np.ndarray

    @property
    def state_index(self) -> np.ndarray:
        return state_keys(self.state)


class ObsCodec:
    """Observation <-> integer key codes for one `ObservationLayout`.

    The observation space is finite: 27 states x (n_da + 1) DAs x 8 slot patterns x 3
    pointing classes x (n_ho + 1) H-O actions (58,968 keys for the default inventory), so
    a policy on it can be a lookup table.
    """

    def __init__(self, layout: ObservationLayout) -> None:
        self.layout = layout
        self.da_tags = tuple(layout.inventory.da_tags)
        self.ho_actions = tuple(layout.inventory.ho_actions)
        self.n_da = len(self.da_tags) + 1
        self.n_ho = len(self.ho_actions) + 1
        self.dims = (27, self.n_da, 8, 3, self.n_ho)
        self.size = int(np.prod(self.dims))

    def fields(self, obs: np.ndarray) -> ObsFields:
        s = self.layout.slices
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, self.layout.size)
        p = obs[:, s["point"]] > 0.5
        return ObsFields(state=obs[:, s["state"]].reshape(-1, 3, 3).argmax(2),
                         da=obs[:, s["da"]].argmax(1), slots=obs[:, s["slots"]] > 0.5,
                         point=np.where(p[:, 0], np.where(p[:, 1], 1, 2), 0), ho=obs[:, s["ho"]].argmax(1))

    def key(self, f: ObsFields) -> np.ndarray:
        """Full key code of each row."""
        slot_bits = f.slots[:, 0] + 2 * f.slots[:, 1] + 4 * f.slots[:, 2]
        return np.ravel_multi_index((f.state_index, f.da, slot_bits.astype(np.int64), f.point, f.ho), self.dims)

    def all_fields(self) -> ObsFields:
        """The fields of every key code 0..size-1 (in code order)."""
        st, da, bits, point, ho = np.unravel_index(np.arange(self.size), self.dims)
        state = np.stack([st // 9, (st // 3) % 3, st % 3], axis=1)
        slots = np.stack([(bits >> i) & 1 for i in range(3)], axis=1).astype(bool)
        return ObsFields(state, da, slots, point, ho)

    def describe(self, state_index: int, da: int | None = None, bits: int | None = None,
                 point: int | None = None, ho: int | None = None) -> dict[str, Any]:
        """A key (or its first parts) as a readable record (what expert.json stores)."""
        rec: dict[str, Any] = {"state": [Var(v).name for v in (state_index // 9, state_index // 3 % 3,
                                                                state_index % 3)]}
        if da is not None:
            rec["da"] = self.da_tags[da] if da < len(self.da_tags) else "none"
        if bits is not None:
            rec["slots"] = [name for i, name in enumerate(("type", "attribute", "location")) if bits >> i & 1]
        if point is not None:
            rec["point"] = OBS_POINT_CLASSES[point]
        if ho is not None:
            rec["ho"] = self.ho_actions[ho - 1] if ho > 0 else "none"
        return rec

    def parse(self, rec: dict[str, Any], source: object) -> tuple[int, int, int, int, int]:
        """(state index, da, slot bits, point, ho) of a `describe` record."""
        try:
            st = [Var[v].value for v in rec["state"]]
            da = self.da_tags.index(rec["da"]) if rec["da"] != "none" else len(self.da_tags)
            bits = sum(1 << ("type", "attribute", "location").index(s) for s in rec["slots"])
            ho = self.ho_actions.index(rec["ho"]) + 1 if rec["ho"] != "none" else 0
            return int(state_keys(np.array([st]))[0]), da, bits, OBS_POINT_CLASSES.index(rec["point"]), ho
        except (KeyError, ValueError, TypeError, IndexError) as exc:
            raise InputError(source, f"bad expert key {rec!r} ({exc.__class__.__name__})") from None
