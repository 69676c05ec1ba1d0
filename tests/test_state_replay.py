"""The corpus replay (HEL action mapping, turns, features, belief states); the belief rules
themselves are tested in test_belief.py."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from corpus_tools.core.config import Inventory
from corpus_tools.core.errors import InputError
from corpus_tools.core.spec import ACTION_ID, Intent, Var
from corpus_tools.dialogue.belief import Goal
from corpus_tools.dialogue.features import (
    POINT_BELIEF,
    POINT_ELSEWHERE,
    POINT_GOAL,
    POINT_NONE,
    FeatureLayout,
)
from corpus_tools.dialogue.replay import (
    REPLAY_COLUMNS,
    hel_action_of,
    replay_corpus,
    replay_task,
)

INV = Inventory()
GOAL = Goal("red-cup", "cup", "red", "drawer")
A = ACTION_ID
U, M, X = Var.UNKNOWN, Var.MATCH, Var.MISMATCH


# --------------------------------------------------------------------------- HEL move mapping

def move(speaker: str, da: str | None = None, text: str | None = None, point: str | None = None,
         ho: str | None = None, ho_target: str | None = None, type_: str | None = None,
         attr: str | None = None, loc: str | None = None, obj: str | None = None) -> dict:
    return {"speaker": speaker, "text": text, "da": da, "point_target": point, "ho_action": ho,
            "ho_target": ho_target, "ref_type": type_, "ref_attribute": attr, "ref_location": loc,
            "ref_object": obj}


@pytest.mark.parametrize("m, action", [
    (move("HEL", ho="show", ho_target="red-cup"), "verify_object"),
    (move("HEL", "query-yn", "this one?", ho="take-out", ho_target="red-cup"), "verify_object"),
    (move("HEL", "explain", "let me look", ho="open", ho_target="drawer"), "search_location"),
    (move("HEL", "acknowledge", "here", ho="hand-over", ho_target="red-cup"), "hand_over"),
    (move("HEL", ho="put-back", ho_target="red-cup"), "put_back"),
    (move("HEL", "check", "in there?", point="drawer"), "verify_location"),
    (move("HEL", "query-yn", "this one here?", point="shelf"), "verify_location"),
    (move("HEL", "align", "over there?", point="cabinet"), "verify_location"),
    (move("HEL", "check", "a cup, right?", type_="cup"), "verify_type"),
    (move("HEL", "query-yn", "the red one?", attr="red"), "verify_type"),
    (move("HEL", "query-w", "Where is it?"), "ask_location"),
    (move("HEL", "query-w", "What do you need?"), "ask_object"),
    (move("HEL", "query-w", "Somewhere else?"), "ask_object"),
    (move("HEL", ho="close", ho_target="drawer"), "acknowledge"),
    (move("HEL", "acknowledge", "okay"), "acknowledge"),
    (move("HEL", "explain", "it's not here"), "acknowledge"),
    (move("HEL", "check", "right?"), "acknowledge"),
    (move("HEL", "check", "that one?", point="red-cup"), "acknowledge"),
])
def test_hel_move_mapping(m, action):
    assert hel_action_of(m, INV) == A[action]


# --------------------------------------------------------------------------- replay of hand-made tasks

def frame(moves: list[dict], session: str = "s1", task: int = 0) -> pd.DataFrame:
    rows = [{"session_id": session, "task_id": task, "move_idx": i, "start_s": float(i), "end_s": i + 0.5, **m}
            for i, m in enumerate(moves)]
    return pd.DataFrame(rows)


TASK = {"session_id": "s1", "task_id": 0, "target_object": "red-cup", "target_type": "cup",
        "target_attribute": "red", "target_location": "drawer", "success": True, "n_moves": 17}

DIALOGUE = [
    move("ELD", "instruct", "I need the red cup", type_="cup", attr="red"),
    move("HEL", "query-w", "Where is it?"),
    move("ELD", "reply-w", "on the shelf", loc="shelf"),  # a wrong guess
    move("HEL", "explain", "let me look", ho="open", ho_target="shelf"),
    move("HEL", ho="take-out", ho_target="blue-cup"),
    move("HEL", "query-yn", "this one?", ho="show", ho_target="blue-cup"),
    move("ELD", "reply-n", "no"),
    move("ELD", "clarify", "maybe in the drawer", point="drawer", loc="drawer"),
    move("HEL", ho="put-back", ho_target="blue-cup"),
    move("HEL", ho="close", ho_target="shelf"),
    move("HEL", "check", "in there?", point="drawer"),
    move("ELD", "reply-y", "yes"),
    move("HEL", ho="open", ho_target="drawer"),
    move("HEL", ho="take-out", ho_target="red-cup"),
    move("ELD", "reply-y", "that's it"),
    move("HEL", "acknowledge", "here you are", ho="hand-over", ho_target="red-cup"),
    move("ELD", "acknowledge", "thanks"),
]


def test_replay_turns_collapse_silence_and_stop_at_success():
    steps = replay_task(frame(DIALOGUE), TASK, INV)
    assert [s.hel_action for s in steps] == [A["ask_location"], A["search_location"], A["verify_object"],
                                             A["put_back"], A["verify_location"], A["search_location"],
                                             A["verify_object"], A["hand_over"]]
    assert [s.hel_target for s in steps] == [None, "shelf", "blue-cup", "blue-cup", "drawer", "drawer",
                                             "red-cup", "red-cup"]
    silent = [s.turn for s in steps if s.intent == Intent()]
    assert silent == [2, 4, 6]
    merged = steps[3].intent
    assert merged.da == "reply-n" and merged.location == "drawer" and merged.point_target == "drawer"
    assert [s.turn for s in steps] == list(range(8))


def test_merged_eld_act_keeps_the_contentful_da():
    moves = [move("ELD", "ready", "well okay"), move("ELD", "instruct", "get me the red cup", type_="cup"),
             move("HEL", ho="open", ho_target="drawer"), move("ELD", "acknowledge", "okay"),
             move("ELD", "ready", "go on"), move("HEL", "acknowledge", "sure")]
    steps = replay_task(frame(moves), TASK, INV)
    assert [s.intent.da for s in steps] == ["instruct", "acknowledge"]
    assert steps[0].intent.type == "cup"


def test_replay_belief_states_and_the_truth():
    steps = replay_task(frame(DIALOGUE), TASK, INV)
    states = [s.state for s in steps]
    assert states[0] == (M, U, U)  # type given, no location yet
    assert states[1] == (M, M, U)  # ELD said shelf (a wrong guess, which HEL cannot know)
    assert states[2] == (M, M, U)
    assert states[3] == (M, M, X)  # the blue cup in hand rejected; ELD now says drawer
    assert states[4] == (M, M, U)  # put back
    assert states[7] == (M, M, M)  # red cup in hand, ELD confirms
    assert steps[3].true_state == (M, M, X) and steps[1].true_state == (M, M, U)
    assert [s.y_point for s in steps[:4]] == [POINT_NONE, POINT_NONE, POINT_NONE, POINT_BELIEF]


def test_replay_features_and_heads():
    layout = FeatureLayout(INV)
    steps = replay_task(frame(DIALOGUE), TASK, INV)
    names = layout.names

    def active(step):
        return {names[i] for i in np.flatnonzero(step.features)}

    assert active(steps[0]) == {"hel_last=none", "prev_da=none", "ref=none", "turn=0"}
    assert active(steps[1]) == {"hel_last=ask_location", "provided.type", "provided.attribute", "prev_da=instruct",
                                "ref=none", "turn=1"}
    f3 = active(steps[3])
    assert {"hel_last=verify_object", "ref=mismatch", "provided.location", "prev_da=none", "turn=3-4"} <= f3
    assert not any(name.startswith("state.") for name in names)  # the user never reads HEL's belief
    assert "ref=match" in active(steps[5])  # HEL pointed at the drawer, ELD believes the drawer
    s1 = steps[1]
    assert s1.y_da == INV.da_tags.index("reply-w") and s1.y_slots == (False, False, True) and s1.y_ho == 0
    assert steps[2].y_da == len(INV.da_tags) and steps[2].y_slots == (False, False, False)
    assert steps[0].obs.shape == (47,) and steps[0].obs[[0 + 1, 3 + 0, 6 + 0]].tolist() == [1, 1, 1]


def test_reply_n_after_verify_type_marks_the_type_rejected():
    moves = [move("ELD", "instruct", "I want a ball", type_="ball"),
             move("HEL", "check", "a ball, right?", type_="ball"),
             move("ELD", "reply-n", "no"),
             move("HEL", "query-w", "what do you need?")]
    steps = replay_task(frame(moves), TASK, INV)
    assert [s.hel_action for s in steps] == [A["verify_type"], A["ask_object"]]
    assert steps[0].state[0] == M and steps[1].state[0] == X  # provided, then rejected
    assert steps[0].true_state[0] == X
    assert "ref=mismatch" in {FeatureLayout(INV).names[i] for i in np.flatnonzero(steps[1].features)}


def test_pointing_classes_and_hel_first():
    moves = [move("HEL", "query-w", "what can I get you?"),
             move("ELD", "instruct", "that one", point="red-cup"),
             move("HEL", ho="open", ho_target="drawer"),
             move("ELD", None, None, point="green-ball", ho="close")]
    steps = replay_task(frame(moves), TASK, INV)
    assert steps[0].intent == Intent() and steps[0].hel_action == A["ask_object"]
    assert steps[1].y_point == POINT_GOAL and steps[1].state[0] == M
    assert steps[2].y_point == POINT_ELSEWHERE and steps[2].y_ho == INV.ho_actions.index("close") + 1
    assert steps[2].hel_action == -1 and steps[2].state[0] == M  # ELD pointed at a green ball: HEL believes it
    assert steps[2].true_state[0] == X


def test_replay_corpus_rows_columns_and_order():
    t2 = {**TASK, "task_id": 1, "target_object": "blue-ball", "target_type": "ball",
          "target_attribute": "blue", "target_location": "shelf", "success": False}
    m1 = frame(DIALOGUE, task=0)
    m2 = frame([move("ELD", "instruct", "the blue ball", type_="ball", attr="blue"),
                move("HEL", ho="open", ho_target="shelf")], task=1)
    stray = frame([move("ELD", "acknowledge", "hm")]).assign(task_id=None)
    moves = pd.concat([m2, m1, stray], ignore_index=True).sample(frac=1.0, random_state=0)
    tasks = pd.DataFrame([t2, TASK])
    df = replay_corpus(moves, tasks, INV)
    assert tuple(df.columns) == REPLAY_COLUMNS
    assert df.groupby("task_id").size().to_dict() == {0: 8, 1: 1}
    assert df["task_id"].is_monotonic_increasing
    assert df.loc[df.task_id == 1, "task_success"].tolist() == [False]
    assert len(df.iloc[0]["features"]) == FeatureLayout(INV).size
    assert df.loc[df.task_id == 0, "hel_action"].tolist()[-1] == A["hand_over"]


def test_replay_rejects_values_outside_the_inventory():
    bad = frame([move("ELD", "greet", "hello")])
    with pytest.raises(InputError, match="da 'greet'"):
        replay_task(bad, TASK, INV)
    with pytest.raises(InputError, match="target"):
        replay_task(frame(DIALOGUE), {**TASK, "target_object": "golden-harp"}, INV)
