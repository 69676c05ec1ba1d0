"""HEL's hypotheses about ELD's goal and the IM state (O_T, L, O) derived from them.

One implementation of the shared update rules, used by the environment, the
corpus replay and the interactive console:

- from ELD's (perceived) act: a type / attribute / location slot sets that
  hypothesis; an object slot or pointing at an object id sets type and
  attribute from the id; pointing at a location sets the location. Speech
  slots are applied after pointing, so when both name a location the words win.
  A `reply-n` with no slot right after HEL's verify_type (verify_location)
  clears the type (location) hypothesis.
- from HEL's own action: search_location X sets loc_hyp = X, verify_object X
  sets obj_hyp = X, put_back clears obj_hyp, hand_over of the goal object is
  success.

The state compares each hypothesis with ELD's side: O_T with the goal type, L
with ELD's *currently believed* location (which can be a wrong guess), O with
the goal object.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from corpus_tools.core.config import Inventory
from corpus_tools.core.spec import ACTION_ID, Intent, Var

ASK_OBJECT = ACTION_ID["ask_object"]
ASK_LOCATION = ACTION_ID["ask_location"]
VERIFY_TYPE = ACTION_ID["verify_type"]
VERIFY_LOCATION = ACTION_ID["verify_location"]
SEARCH_LOCATION = ACTION_ID["search_location"]
VERIFY_OBJECT = ACTION_ID["verify_object"]
HAND_OVER = ACTION_ID["hand_over"]
PUT_BACK = ACTION_ID["put_back"]
ACKNOWLEDGE = ACTION_ID["acknowledge"]

#: How HEL's last referent relates to ELD's side (a user-context feature).
REF_NONE, REF_MATCH, REF_MISMATCH = 0, 1, 2
REF_NAMES = ("none", "match", "mismatch")

#: What each HEL action refers to: a type, a location, an object, or nothing.
_REFERENT_KIND = {VERIFY_TYPE: "type", VERIFY_LOCATION: "location", SEARCH_LOCATION: "location",
                  VERIFY_OBJECT: "object", HAND_OVER: "object", PUT_BACK: "object"}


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
    """HEL's current beliefs; None = not hypothesised yet."""

    type: str | None = None
    attribute: str | None = None
    location: str | None = None
    object: str | None = None


_UNKNOWN, _MATCH, _MISMATCH = Var.UNKNOWN, Var.MATCH, Var.MISMATCH


def _var(value: str | None, target: str | None) -> Var:
    if value is None:
        return _UNKNOWN
    return _MATCH if value == target else _MISMATCH


def state_of(hyp: Hypotheses, goal: Goal, believed_location: str | None) -> tuple[Var, Var, Var]:
    """The IM state (O_T, L, O) of `hyp` against ELD's goal and believed location."""
    return (_var(hyp.type, goal.type), _var(hyp.location, believed_location),
            _var(hyp.object, goal.object))


def has_slot(intent: Intent) -> bool:
    """Whether the act carries any referent (a speech slot or a pointing target)."""
    return any(v is not None for v in (intent.type, intent.attribute, intent.location,
                                       intent.object, intent.point_target))


def update_from_user(hyp: Hypotheses, intent: Intent, last_hel: int | None,
                     inventory: Inventory) -> Hypotheses:
    """Hypotheses after ELD's act `intent`, given HEL's previous action id (None at the start)."""
    type_, attr, loc, obj = hyp
    if intent.da == "reply-n" and not has_slot(intent):
        if last_hel == VERIFY_TYPE:
            type_ = None
        elif last_hel == VERIFY_LOCATION:
            loc = None
    if intent.object is not None:
        parts = inventory.split_object(intent.object)
        if parts is not None:
            attr, type_ = parts
    point = intent.point_target
    if point is not None:
        if point in inventory.locations:
            loc = point
        else:
            parts = inventory.split_object(point)
            if parts is not None:
                attr, type_ = parts
    if intent.type is not None:
        type_ = intent.type
    if intent.attribute is not None:
        attr = intent.attribute
    if intent.location is not None:
        loc = intent.location
    return Hypotheses(type_, attr, loc, obj)


def update_from_hel(hyp: Hypotheses, action: int, target: str | None) -> Hypotheses:
    """Hypotheses after HEL's own action `action` on `target` (a location or object id)."""
    if action == SEARCH_LOCATION and target is not None:
        return hyp._replace(location=target)
    if action == VERIFY_OBJECT and target is not None:
        return hyp._replace(object=target)
    if action == PUT_BACK:
        return hyp._replace(object=None)
    return hyp


def default_target(hyp: Hypotheses, action: int) -> str | None:
    """What HEL's action refers to when no explicit target is given: its own hypothesis."""
    kind = _REFERENT_KIND.get(action)
    return None if kind is None else getattr(hyp, kind)


def referent_match(action: int | None, target: str | None, goal: Goal,
                   believed_location: str | None) -> int:
    """REF_MATCH / REF_MISMATCH when HEL's action `action` referred to `target` (a type for
    verify_type, a location for verify/search_location, an object for verify_object /
    hand_over / put_back), compared with ELD's goal or believed location; else REF_NONE."""
    kind = _REFERENT_KIND.get(action) if action is not None else None
    if kind is None or target is None:
        return REF_NONE
    wanted = {"type": goal.type, "location": believed_location, "object": goal.object}[kind]
    return REF_MATCH if target == wanted else REF_MISMATCH


Adjust = Callable[[Hypotheses, Hypotheses], Hypotheses]


class StateTracker:
    """Keeps HEL's hypotheses for one task and applies the shared update rules.

    `adjust(old, new) -> new'` lets a caller corrupt an update before it is kept
    (the environment's error injection); the corpus replay passes none.
    """

    def __init__(self, goal: Goal, believed_location: str | None = None,
                 inventory: Inventory | None = None) -> None:
        self.goal = goal
        self.inventory = inventory or Inventory()
        self.believed_location = goal.location if believed_location is None else believed_location
        self.hyp = Hypotheses()
        self.last_hel: int | None = None
        self.last_target: str | None = None
        self.success = False

    @property
    def state(self) -> tuple[Var, Var, Var]:
        return state_of(self.hyp, self.goal, self.believed_location)

    def observe_user(self, intent: Intent, adjust: Adjust | None = None) -> Hypotheses:
        new = update_from_user(self.hyp, intent, self.last_hel, self.inventory)
        self.hyp = adjust(self.hyp, new) if adjust is not None else new
        return self.hyp

    def observe_hel(self, action: int, target: str | None = None) -> Hypotheses:
        """Apply HEL's action; a missing target defaults to the matching hypothesis
        (the type / location / object HEL holds)."""
        if target is None:
            target = default_target(self.hyp, action)
        if action == HAND_OVER:
            self.success = self.success or target == self.goal.object
        self.hyp = update_from_hel(self.hyp, action, target)
        self.last_hel, self.last_target = action, target
        return self.hyp

    def referent_match(self) -> int:
        """How HEL's last referent relates to ELD's goal / belief (REF_* constant)."""
        return referent_match(self.last_hel, self.last_target, self.goal, self.believed_location)


def clean_state(pre: Hypotheses, clean: Intent, last_hel: int | None, goal: Goal, believed: str,
                inventory: Inventory) -> tuple[Var, Var, Var]:
    """The state HEL would hold had ELD's act been perceived correctly: the clean act integrated
    into the hypotheses HEL held before it (`pre`), by the shared update rules."""
    return state_of(update_from_user(pre, clean, last_hel, inventory), goal, believed)
