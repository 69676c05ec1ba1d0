"""The user-model interface: ELD's context as a feature vector, ELD's act as four output heads.

The environment asks a `UserPolicy` for head probabilities on every possible context once
(`HeadTable`, shared read-only by environments with the same user), samples the heads per turn
and realises them into a clean intent. The corpus replay writes the same context vectors
(`dialogue.features.FeatureLayout`) and head targets (`USER_HEADS`), so a behaviour-cloned
simulator is a drop-in `UserPolicy`; `RuleUser` is the hand-written one. docs/ARCHITECTURE.md,
"simulator".
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from corpus_tools.core.config import Inventory
from corpus_tools.core.spec import (
    ACTION_NAMES,
    N_ACTIONS,
    IntentCodec,
    IntentCodes,
)
from corpus_tools.dialogue.belief import (
    HAND_OVER,
    REF_MISMATCH,
    REF_NAMES,
    SEARCH_LOCATION,
    VERIFY_LOCATION,
    VERIFY_OBJECT,
    VERIFY_TYPE,
)
from corpus_tools.dialogue.features import (
    ANSWER_DAS,
    HEL_NONE,
    POINT_BELIEF,
    POINT_ELSEWHERE,
    POINT_GOAL,
    FeatureLayout,
    user_heads,
)


class UserPolicy(Protocol):
    """What the environment calls: head probabilities for a batch of context vectors.

    Returns {"da": [B, n_da+1], "reference": [B, n_da+1, N_REFERENCES], "ho": [B, n_ho+1]}.
    "reference" is the distribution of what ELD refers to given each DA: the slot pattern it says
    (`SLOT_PATTERNS`: bit 0 type, 1 attribute, 2 location) and where it points (`POINT_CLASSES`),
    as code pattern + 8 * point, so that what ELD says fits how it says it (an "Okay." says no
    colour; "that one there" as a clarification comes with a pointing at the object). Categorical
    rows sum to 1. Each row must depend on its feature vector only: the
    environment evaluates the policy once on every context (`HeadTable`).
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
    truthfully (against its goal and believed location), restates what it has not said yet
    and what HEL just expressed wrongly, rarely stays silent. It knows only what HEL said
    and did (the context features), never HEL's hypotheses. Used in tests and as the
    fallback user model."""

    def __init__(self, inventory: Inventory | None = None, layout: FeatureLayout | None = None) -> None:
        self.inventory = inventory or Inventory()
        self.layout = layout or FeatureLayout(self.inventory)
        heads = user_heads(self.inventory)
        n_sit = (N_ACTIONS + 1) * 3
        self._da = np.zeros((n_sit, len(heads["da"])))
        self._slots = np.zeros((n_sit, 8, 3))  # [situation, need code, slot]: independent Bernoullis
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
        given = features[:, sl["provided"]] > 0.5
        s = hel * 3 + ref
        # ELD restates what it has not given yet, and what HEL just got wrong in what it said or did
        wrong = ref == REF_MISMATCH
        wrong_object = wrong & np.isin(hel, (VERIFY_TYPE, VERIFY_OBJECT, HAND_OVER))
        wrong_place = wrong & np.isin(hel, (VERIFY_LOCATION, SEARCH_LOCATION))
        code = ((~given[:, 0] | wrong_object).astype(np.int64) + 2 * (~given[:, 1] | wrong_object)
                + 4 * (~given[:, 2] | wrong_place))
        slots = patterns_from_bits(self._slots[s, code])  # the rule's slots and pointing: independent
        reference = independent_references(slots, self._point[s])  # the same for every DA (a read-only view)
        n_da = self._da.shape[1]
        return {"da": self._da[s], "reference": np.broadcast_to(reference[:, None, :], (len(s), n_da, N_REFERENCES)),
                "ho": self._ho[s]}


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

#: The slot patterns "slots" ranges over: pattern k says type if bit 0, attribute if bit 1,
#: location if bit 2.
SLOT_PATTERNS = np.array([[(k >> i) & 1 for i in range(3)] for k in range(8)], bool)


def pattern_codes(bits: np.ndarray) -> np.ndarray:
    """Pattern codes [n] of slot bits [n, 3] (type, attribute, location)."""
    return (np.asarray(bits) > 0.5).astype(np.int64) @ np.array([1, 2, 4])


def patterns_from_bits(p: np.ndarray) -> np.ndarray:
    """Pattern probabilities [B, 8] of three independent Bernoulli slot probabilities p [B, 3]."""
    return np.where(SLOT_PATTERNS[None], p[:, None, :], 1.0 - p[:, None, :]).prod(axis=2)


#: Reference codes: slot pattern + N_PATTERNS * pointing class.
N_PATTERNS, N_POINTS = len(SLOT_PATTERNS), 4
N_REFERENCES = N_PATTERNS * N_POINTS


def reference_codes(slot_bits: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Reference codes [n] of slot bits [n, 3] and pointing classes [n]."""
    return pattern_codes(slot_bits) + N_PATTERNS * np.asarray(point, np.int64)


def independent_references(patterns: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Reference probabilities [B, N_REFERENCES] of independent patterns [B, 8] and pointing [B, 4]."""
    return (point[:, :, None] * patterns[:, None, :]).reshape(len(patterns), N_REFERENCES)


#: Columns of the uniforms `sample_heads` consumes, in order.
HEAD_UNIFORMS = ("da", "reference", "ho")


#: The categorical heads, in the order their cumulative weights sit side by side.
CATEGORICAL_HEADS = ("da", "ho")
_CATEGORICAL_U = [HEAD_UNIFORMS.index(h) for h in CATEGORICAL_HEADS]


def inverse_cdf(cum: np.ndarray, u: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Categories [B, H] drawn by uniforms u [B, H] from H heads whose cumulative (unnormalised)
    weights lie side by side in cum [B, sum(sizes)]: per head, how many of its cumulative
    weights are <= u * its total, capped at its last category. (The comparisons run on the
    transposed block, one head's rows at a time, so that every array operation runs along the
    batch rather than along a head's few categories; the result is the transpose of [H, B].)"""
    cum_t = np.ascontiguousarray(cum.T)
    out = np.empty((len(sizes), len(cum)), np.int64)
    start = 0
    for h, k in enumerate(int(x) for x in sizes):
        below = cum_t[start:start + k] <= u[:, h] * cum_t[start + k - 1]
        counts = below.view(np.uint8).sum(axis=0, dtype=np.uint8 if k < 256 else np.int64)
        np.minimum(counts, k - 1, out=out[h])
        start += k
    return out.T


_REFERENCE_U = HEAD_UNIFORMS.index("reference")


def _heads(categories: np.ndarray, reference_cum: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
    """da, slots [B, 3] bool, point and ho from the categorical draws and the cumulative reference
    weights [B, N_REFERENCES] given the DA drawn (`categories[:, 0]`)."""
    ref = inverse_cdf(reference_cum, u[:, [_REFERENCE_U]], np.array([N_REFERENCES]))[:, 0]
    return {"da": categories[:, 0], "slots": SLOT_PATTERNS[ref % N_PATTERNS], "point": ref // N_PATTERNS,
            "ho": categories[:, 1]}


def sample_heads(probs: dict[str, np.ndarray], u: np.ndarray) -> dict[str, np.ndarray]:
    """Inverse-CDF sampling of every head from uniforms u [B, 3] (columns HEAD_UNIFORMS), the
    reference given the DA; the same uniforms give the same samples whatever the batch size."""
    sizes = np.array([probs[h].shape[1] for h in CATEGORICAL_HEADS])
    cum = np.concatenate([np.cumsum(probs[h], axis=1) for h in CATEGORICAL_HEADS], axis=1)
    categories = inverse_cdf(cum, u[:, _CATEGORICAL_U], sizes)
    given_da = probs["reference"][np.arange(len(categories)), categories[:, 0]]
    return _heads(categories, np.cumsum(given_da, axis=1), u)


def restrict_ho(ho: np.ndarray, feasible: np.ndarray) -> np.ndarray:
    """H-O probabilities [B, K] renormalised over the feasible acts `feasible` [B or 1, K] (bool);
    uniform over them where the model gives them no mass."""
    masked = ho * feasible
    total = masked.sum(1, keepdims=True)
    fallback = np.broadcast_to(feasible / feasible.sum(1, keepdims=True), masked.shape)
    return np.where(total > 0, masked / np.where(total > 0, total, 1), fallback)


def no_opening_answer(da: np.ndarray, opening: np.ndarray, answers: np.ndarray) -> np.ndarray:
    """DA probabilities [K, n_da + 1] with the answer tags (`answers`, column indices) removed, and
    the rest renormalised, in the `opening` contexts (before HEL's first action nothing was asked:
    a behaviour-cloned model still gives "That one." a little mass there)."""
    out = da.copy()
    rows = np.flatnonzero(opening)
    out[np.ix_(rows, answers)] = 0.0
    out[rows] /= out[rows].sum(1, keepdims=True)
    return out


class HeadTable:
    """A user policy's head distributions for every context, computed once.

    The context vector takes `FeatureLayout.n_contexts` values, so the policy is evaluated
    on all of them in one batch at construction (a `UserPolicy` is a function of its
    features); a turn then costs one table lookup instead of encoding features and calling
    the model. `ho_feasible` [2, n_ho + 1] bool is what ELD can do with no location open
    (row 0) and with one open (row 1): ELD's H-O head is restricted to it (`restrict_ho`).
    `sample` gives what `sample_heads` gives on those probabilities. The arrays are read-only,
    so that one table can serve many environments (`shared`).
    """

    def __init__(self, user: UserPolicy, layout: FeatureLayout, ho_feasible: np.ndarray) -> None:
        self.layout = layout
        contexts = layout.contexts()
        probs = dict(user.probs(layout.encode_batch(*contexts)))
        tags = user_heads(layout.inventory)["da"]
        probs["da"] = no_opening_answer(np.asarray(probs["da"]), contexts[0] == HEL_NONE,
                                        np.array([tags.index(t) for t in ANSWER_DAS if t in tags], np.intp))
        self.reference = np.cumsum(probs["reference"], axis=2)  # [context, da, reference] cumulative
        self.sizes = np.array([probs[h].shape[1] for h in CATEGORICAL_HEADS])
        #: [opened, context, da | ho cumulative weights]
        self.cum = np.empty((len(ho_feasible), len(self.reference), self.sizes.sum()))
        n_da = self.sizes[0]
        np.cumsum(probs["da"], axis=1, out=self.cum[0, :, :n_da])
        self.cum[1:, :, :n_da] = self.cum[0, :, :n_da]
        for i, feasible in enumerate(ho_feasible):
            np.cumsum(restrict_ho(probs["ho"], feasible[None, :]), axis=1, out=self.cum[i, :, n_da:])
        for array in (self.reference, self.sizes, self.cum):
            array.flags.writeable = False
        self._rows = self.cum.reshape(-1, self.cum.shape[2])  # [opened * n_contexts + context, ...]
        self._n_da = self.reference.shape[1]
        self._reference_rows = self.reference.reshape(-1, N_REFERENCES)  # [context * (n_da+1) + da, ...]

    @classmethod
    def shared(cls, user: UserPolicy, layout: FeatureLayout, ho_feasible: np.ndarray) -> HeadTable:
        """The table of (user, layout, ho_feasible), reused while one of equal content was built
        recently: the key is the user's class and a digest of its attributes, of the layout's
        and of ho_feasible (`content_digest`), so a changed model gives a new table. A user
        whose attributes hold something the digest cannot read (a callable, a torch module)
        gets a table of its own every time."""
        parts = (content_digest(user), content_digest(layout), content_digest(np.asarray(ho_feasible)))
        if any(p is None for p in parts):
            return cls(user, layout, ho_feasible)
        key = (type(user), *parts)
        table = _TABLES.get(key)
        if table is None:
            table = _TABLES[key] = cls(user, layout, ho_feasible)
            if len(_TABLES) > SHARED_TABLES:
                _TABLES.popitem(last=False)
        else:
            _TABLES.move_to_end(key)
        return table

    def sample(self, key: np.ndarray, opened: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        """Heads for context keys `key` (`FeatureLayout.context_key`), `opened` (int 0/1: a
        location is open) and uniforms u [B, 3] (columns HEAD_UNIFORMS)."""
        cum = self._rows.take(opened * len(self.reference) + key, axis=0)
        categories = inverse_cdf(cum, u[:, _CATEGORICAL_U], self.sizes)
        return _heads(categories, self._reference_rows.take(key * self._n_da + categories[:, 0], axis=0), u)


#: How many recently used head tables `HeadTable.shared` keeps (one is about 70 MB, most of it the
#: reference weights per context and DA).
SHARED_TABLES = 4
_TABLES: OrderedDict[tuple[Any, ...], HeadTable] = OrderedDict()


def content_digest(obj: object) -> bytes | None:
    """A digest of an object's content: numbers, strings, numpy arrays, slices, tuples, lists,
    dicts and (recursively) the attributes of plain objects, with their types; None if it holds
    anything else (a function, a torch module), whose content cannot be compared this way."""
    h = hashlib.blake2b(digest_size=20)
    seen: dict[int, int] = {}  # objects fed so far (shared or cyclic references): their order

    def feed(x: object) -> bool:
        h.update(type(x).__qualname__.encode() + b"\0")
        if x is None or isinstance(x, (bool, int, float, complex, str, bytes, slice)):
            h.update(repr(x).encode() + b"\0")
            return True
        if isinstance(x, np.ndarray):
            if x.dtype.hasobject:
                return False
            h.update(f"{x.dtype.str}{x.shape}".encode())
            h.update(np.ascontiguousarray(x).tobytes())
            return True
        if isinstance(x, np.generic):
            return feed(x.item())
        if isinstance(x, (tuple, list)):
            h.update(str(len(x)).encode() + b"\0")
            return all(feed(v) for v in x)
        if isinstance(x, dict):
            h.update(str(len(x)).encode() + b"\0")
            return all(feed(k) and feed(v) for k, v in sorted(x.items(), key=lambda kv: repr(kv[0])))
        attrs = getattr(x, "__dict__", None)
        if attrs is None or type(x).__module__ == "builtins":
            return False
        if id(x) in seen:
            h.update(f"@{seen[id(x)]}".encode())
            return True
        seen[id(x)] = len(seen)
        return feed(attrs)

    return h.digest() if feed(obj) else None


def realise_batch(heads: dict[str, np.ndarray], goal_type: np.ndarray, goal_attr: np.ndarray,
                  belief: np.ndarray, codec: IntentCodec, u_elsewhere: np.ndarray) -> IntentCodes:
    """Clean intents (codes) from head samples: slot values from ELD's goal and believed location
    `belief`; pointing "elsewhere" takes another location with `u_elsewhere`; speech slots need a
    DA (silence carries no words). Every field is a new array (callers may set rows in place)."""
    speech = heads["da"] < codec.n_da
    da = np.where(speech, heads["da"], -1)
    slots = heads["slots"]
    says_t, says_a = slots[:, 0] & speech, slots[:, 1] & speech
    t = np.where(says_t, goal_type, -1)
    a = np.where(says_a, goal_attr, -1)
    loc = np.where(slots[:, 2] & speech, belief, -1)
    goal_obj = codec.object_code(goal_type, goal_attr)
    obj = np.where(says_t & says_a, goal_obj, -1)
    k = (u_elsewhere * (codec.n_locs - 1)).astype(np.int64)
    elsewhere = k + (k >= belief)
    pc = heads["point"]
    point = np.where(pc == POINT_BELIEF, belief, np.where(pc == POINT_GOAL, codec.n_locs + goal_obj,
                                                          np.where(pc == POINT_ELSEWHERE, elsewhere, -1)))
    return IntentCodes(da, t, a, loc, obj, point, heads["ho"] - 1)
