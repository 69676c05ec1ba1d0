"""Corpus replay: the moves table -> one row per turn (ELD act + HEL's response).

What the user simulator is fit on (ELD's context -> ELD's next act) and what the corpus-derived
expert counts (IM state + ELD act -> HEL's action), with HEL's belief from the shared rules
(`belief.BeliefTracker`). How HEL moves map to actions, how ELD moves merge into acts, and what a
row (`REPLAY_COLUMNS`) holds before and after ELD's act: docs/ARCHITECTURE.md, "Corpus replay".
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from corpus_tools.core.config import Inventory
from corpus_tools.core.errors import InputError
from corpus_tools.core.spec import ACTION_ID, Intent, IntentCodec
from corpus_tools.dialogue.belief import (
    HAND_OVER,
    REF_NONE,
    BeliefTracker,
    Goal,
    Hypotheses,
    referent_match,
    referent_values,
    true_state,
)
from corpus_tools.dialogue.features import FeatureLayout, ObservationLayout, point_class

_WHERE = re.compile(r"\bwhere\b", re.IGNORECASE)
_SHOW = ("show", "take-out")
_HO_ACTION = {"open": ACTION_ID["search_location"], "hand-over": ACTION_ID["hand_over"],
              "put-back": ACTION_ID["put_back"], **{h: ACTION_ID["verify_object"] for h in _SHOW}}
_POINT_CHECK = ("check", "query-yn", "align")
_VERIFY_DA = ("check", "query-yn")
_FILLER_DA = ("acknowledge", "ready")
_MOVE_FIELDS = ("speaker", "text", "da", "point_target", "ho_action", "ho_target",
                "ref_type", "ref_attribute", "ref_location", "ref_object")
REPLAY_COLUMNS = ("session_id", "task_id", "turn", "features", "y_da", "y_type", "y_attribute", "y_location",
                  "y_point", "y_ho", "O_T", "L", "O", "true_O_T", "true_L", "true_O", "da", "type", "attribute", "location", "object",
                  "point_target", "ho_action", "hel_action", "hel_target", "obs", "task_success")


@dataclass(frozen=True)
class Step:
    """One replayed turn (docs/ARCHITECTURE.md, "Corpus replay")."""

    session_id: str
    task_id: int
    turn: int
    features: np.ndarray
    y_da: int
    y_slots: tuple[bool, bool, bool]
    y_point: int
    y_ho: int
    state: tuple[int, int, int]
    true_state: tuple[int, int, int]
    intent: Intent
    obs: np.ndarray
    hel_action: int
    hel_target: str | None
    task_success: bool

    def row(self) -> dict[str, Any]:
        return {"session_id": self.session_id, "task_id": self.task_id, "turn": self.turn,
                "features": self.features, "y_da": self.y_da, "y_type": self.y_slots[0],
                "y_attribute": self.y_slots[1], "y_location": self.y_slots[2], "y_point": self.y_point,
                "y_ho": self.y_ho, "O_T": self.state[0], "L": self.state[1], "O": self.state[2],
                "true_O_T": self.true_state[0], "true_L": self.true_state[1], "true_O": self.true_state[2],
                **self.intent.to_dict(), "hel_action": self.hel_action, "hel_target": self.hel_target,
                "obs": self.obs, "task_success": self.task_success}


def _value(v: object) -> str | None:
    """A nullable string cell (pandas gives None, NaN or pd.NA for missing)."""
    return v if isinstance(v, str) and v != "" else None


def hel_action_of(move: dict[str, str | None], inventory: Inventory) -> int:
    """The action id of one HEL move (docs/ARCHITECTURE.md, "Corpus replay" rules; close alone -> acknowledge)."""
    ho, da, point = move["ho_action"], move["da"], move["point_target"]
    if ho in _HO_ACTION:
        return _HO_ACTION[ho]
    if point is not None and point in inventory.locations and da in _POINT_CHECK:
        return ACTION_ID["verify_location"]
    if da in _VERIFY_DA and point is None and (move["ref_type"] or move["ref_attribute"]):
        return ACTION_ID["verify_type"]
    if da == "query-w":
        return ACTION_ID["ask_location"] if _WHERE.search(move["text"] or "") else ACTION_ID["ask_object"]
    return ACTION_ID["acknowledge"]


def _hel_target(action: int, move: dict[str, str | None]) -> str | None:
    if action in (ACTION_ID["search_location"], ACTION_ID["verify_object"], ACTION_ID["hand_over"],
                  ACTION_ID["put_back"]):
        return move["ho_target"] if move["ho_action"] != "close" else None
    if action == ACTION_ID["verify_location"]:
        return move["point_target"]
    if action == ACTION_ID["verify_type"]:
        return move["ref_type"]
    return None


def _merge_eld(moves: list[dict[str, str | None]]) -> Intent:
    def last(key: str) -> str | None:
        return next((m[key] for m in reversed(moves) if m[key] is not None), None)

    das = [m["da"] for m in moves if m["da"] is not None]
    return Intent(da=next((d for d in das if d not in _FILLER_DA), das[0] if das else None),
                  type=last("ref_type"), attribute=last("ref_attribute"), location=last("ref_location"),
                  object=last("ref_object"), point_target=last("point_target"), ho_action=last("ho_action"))


def _check_move(m: dict[str, str | None], inv: Inventory, where: str) -> None:
    checks = (("speaker", ("ELD", "HEL")), ("da", inv.da_tags), ("ho_action", inv.ho_actions),
              ("ref_type", inv.types), ("ref_attribute", inv.attributes), ("ref_location", inv.locations),
              ("ref_object", inv.objects))
    for key, allowed in checks:
        if m[key] is not None and m[key] not in allowed:
            raise InputError("moves table", f"{where}: {key} {m[key]!r} outside the inventory")
    for key in ("point_target", "ho_target"):
        if m[key] is not None and not inv.is_target(m[key]):
            raise InputError("moves table", f"{where}: {key} {m[key]!r} is neither a location nor an object")


def _events(moves: list[dict[str, str | None]], inv: Inventory) -> list[tuple]:
    """("ELD", [moves]) and ("HEL", action, target) events with the merging / collapsing rules."""
    events: list[tuple] = []
    for m in moves:
        if m["speaker"] == "ELD":
            if events and events[-1][0] == "ELD":
                events[-1][1].append(m)
            else:
                events.append(("ELD", [m]))
            continue
        action = hel_action_of(m, inv)
        prev = events[-1] if events and events[-1][0] == "HEL" else None
        if prev is not None and m["ho_action"] == "close" and prev[1] == ACTION_ID["put_back"]:
            action = ACTION_ID["put_back"]
        target = _hel_target(action, m)
        if prev is not None and prev[1] == action:
            events[-1] = ("HEL", action, target if target is not None else prev[2])
        else:
            events.append(("HEL", action, target))
    return events


def _turns(events: list[tuple]) -> list[tuple[Intent, int, str | None]]:
    """(ELD act, HEL action, target) per turn; silence between two HEL actions, -1 for no HEL."""
    turns: list[tuple[Intent, int, str | None]] = []
    pending: Intent | None = None
    for ev in events:
        if ev[0] == "ELD":
            pending = _merge_eld(ev[1])
        else:
            turns.append((pending if pending is not None else Intent(), ev[1], ev[2]))
            pending = None
    if pending is not None:
        turns.append((pending, -1, None))
    return turns


def _field(task_row: Any, key: str, default: Any = None) -> Any:
    """A field of a task row given as a dict, a pandas Series or an itertuples namedtuple."""
    if isinstance(task_row, (dict, pd.Series)):
        return task_row.get(key, default)
    return getattr(task_row, key, default)


def _goal(task_row: Any, inv: Inventory) -> Goal:
    obj, loc = _value(_field(task_row, "target_object")), _value(_field(task_row, "target_location"))
    if obj is None or inv.split_object(obj) is None or loc not in inv.locations:
        raise InputError("tasks table", f"task {_field(task_row, 'session_id')}/{_field(task_row, 'task_id')}: "
                                        f"target {obj!r} at {loc!r} is not an inventory object and location")
    return Goal.from_object(obj, loc, inv)


def replay_task(moves_of_task: pd.DataFrame, task_row: Any, inventory: Inventory | None = None,
                layout: FeatureLayout | None = None, obs_layout: ObservationLayout | None = None) -> list[Step]:
    """Replay one task's moves (any order; sorted by move_idx here) against its task row
    (a Series, dict or namedtuple with the tasks-table fields)."""
    inv = inventory or Inventory()
    layout = layout or FeatureLayout(inv)
    obs_layout = obs_layout or ObservationLayout(inv)
    goal = _goal(task_row, inv)
    session_id, task_id = str(_field(task_row, "session_id")), int(_field(task_row, "task_id"))
    success_flag = bool(_field(task_row, "success", False))
    ordered = moves_of_task.sort_values("move_idx", kind="stable")
    moves = []
    for rec in ordered.to_dict("records"):
        m = {k: _value(rec.get(k)) for k in _MOVE_FIELDS}
        _check_move(m, inv, f"session {session_id} task {task_id} move {rec.get('move_idx')}")
        moves.append(m)
    return _replay_turns(_turns(_events(moves, inv)), goal, inv, layout, obs_layout,
                         session_id, task_id, success_flag)


def _replay_turns(turns: list[tuple[Intent, int, str | None]], goal: Goal, inv: Inventory,
                  layout: FeatureLayout, obs_layout: ObservationLayout, session_id: str, task_id: int,
                  task_success: bool) -> list[Step]:
    tracker = BeliefTracker(inv)
    codec = tracker.codec
    believed = goal.location
    heads_da = {t: i for i, t in enumerate(inv.da_tags)}
    provided = [False, False, False]
    prev_da: str | None = None
    ref = REF_NONE
    steps = []
    for t, (intent, action, target) in enumerate(turns):
        feats = layout.encode(tracker.last_hel, provided, prev_da, ref, t)
        point = intent.point_target
        stated = intent.location or (point if point in inv.locations else None)
        if stated is not None:
            believed = stated
        tracker.observe_user(intent)
        state = tuple(int(v) for v in tracker.state)
        truth = tuple(int(v) for v in true_state_of(tracker.hyp, goal, believed, codec))
        has_obj = intent.object is not None
        slots = (intent.type is not None or has_obj, intent.attribute is not None or has_obj,
                 intent.location is not None)
        steps.append(Step(session_id, task_id, t, feats,
                          y_da=heads_da[intent.da] if intent.da is not None else len(inv.da_tags),
                          y_slots=slots, y_point=point_class(point, goal, believed),
                          y_ho=inv.ho_actions.index(intent.ho_action) + 1 if intent.ho_action else 0,
                          state=state, true_state=truth, intent=intent, obs=obs_layout.encode(state, intent),
                          hel_action=action, hel_target=target, task_success=task_success))
        point_obj = point is not None and point not in inv.locations
        provided = [provided[0] or slots[0] or point_obj, provided[1] or slots[1] or point_obj,
                    provided[2] or slots[2] or (point is not None and not point_obj)]
        prev_da = intent.da
        if action >= 0:
            held = tracker.hyp.object
            success = action == HAND_OVER and (target or held) == goal.object
            if success:
                break
            tracker.observe_hel(action, target)
            ref = expressed_referent(action, tracker.last_target, goal, believed, codec)
    return steps


def true_state_of(hyp: Hypotheses, goal: Goal, believed: str | None, codec: IntentCodec) -> np.ndarray:
    """`belief.true_state` for one dialogue given by names."""
    inv = codec.inventory
    h = np.array([[inv.types.index(hyp.type) if hyp.type else -1, -1,
                   inv.locations.index(hyp.location) if hyp.location else -1,
                   inv.objects.index(hyp.object) if hyp.object else -1]])
    return true_state(h, np.array([inv.types.index(goal.type)]),
                      np.array([inv.locations.index(believed) if believed else -1]),
                      np.array([inv.objects.index(goal.object)]))[0]


def expressed_referent(action: int, target: str | None, goal: Goal, believed: str | None,
                       codec: IntentCodec) -> int:
    """`belief.referent_match` for one HEL action given by names."""
    inv = codec.inventory
    values = referent_values(action, inv)
    code = values.index(target) if target in values else -1
    return int(referent_match(np.array([action]), np.array([code]), np.array([inv.types.index(goal.type)]),
                              np.array([inv.locations.index(believed) if believed else -1]),
                              np.array([inv.objects.index(goal.object)]))[0])


def replay_corpus(moves_df: pd.DataFrame, tasks_df: pd.DataFrame, inventory: Inventory | None = None
                  ) -> pd.DataFrame:
    """All tasks' turns as one DataFrame with `REPLAY_COLUMNS` (moves outside a task are ignored)."""
    inv = inventory or Inventory()
    layout, obs_layout = FeatureLayout(inv), ObservationLayout(inv)
    moves = moves_df[moves_df["task_id"].notna()]
    groups = {(str(s), int(t)): g for (s, t), g in moves.groupby(["session_id", "task_id"], sort=False)}
    rows: list[dict[str, Any]] = []
    for task in tasks_df.sort_values(["session_id", "task_id"], kind="stable").itertuples(index=False):
        group = groups.get((str(task.session_id), int(task.task_id)))
        if group is None:
            continue
        rows.extend(s.row() for s in replay_task(group, task, inv, layout, obs_layout))
    df = pd.DataFrame(rows, columns=list(REPLAY_COLUMNS))
    int_cols = ["task_id", "turn", "y_da", "y_point", "y_ho", "O_T", "L", "O", "true_O_T", "true_L", "true_O",
                "hel_action"]
    return df.astype({c: "int64" for c in int_cols} | {c: bool for c in ("y_type", "y_attribute", "y_location",
                                                                           "task_success")})
