"""chat: goal parsing, the scene, gestures, and scripted console sessions (stub and trained perception).
HEL never needs the goal: `--goal` only places and scores it."""

from __future__ import annotations

import io
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from corpus_tools.cli import main
from corpus_tools.core.config import CorpusConfig, Inventory
from corpus_tools.core.spec import ACTION_ID, Intent
from corpus_tools.corpus.parse import parse_corpus
from corpus_tools.dialogue.belief import Goal
from corpus_tools.dialogue.replay import replay_corpus
from corpus_tools.evaluation.chat import (
    ChatWorld,
    Perceiver,
    build_scene,
    chat,
    parse_goal,
)
from corpus_tools.perception.extractor import ActionExtractor, Lexicon
from corpus_tools.perception.train_da import DATrainConfig, prepare_table, train_da
from corpus_tools.policy.policies import CorpusExpert, RulePolicy

FIXTURE_RAW = Path(__file__).resolve().parents[1] / "data" / "raw" / "fixture"
INV = Inventory()
SCRIPT = "I want the red cup\nit is in the drawer\nyes that one\nyes\nyes thanks\n"
GOAL = "red-cup@drawer"


def keyword_da(texts: Sequence[str]) -> list[str]:
    """A stub DA classifier: yes/no/where by keyword, instruct otherwise."""
    out = []
    for t in texts:
        words = t.lower().split()
        out.append("reply-y" if "yes" in words else "reply-n" if "no" in words else
                   "query-w" if "where" in words else "instruct")
    return out


def perceiver() -> Perceiver:
    return Perceiver(keyword_da, ActionExtractor(Lexicon.from_inventory(INV)), INV)


class Always:
    """A policy that always proposes the same action (to exercise the illegal-action path)."""

    name = "always"

    def __init__(self, action: int) -> None:
        self.action = action

    def act(self, obs: np.ndarray, mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return np.full(len(obs), self.action)


@pytest.mark.parametrize("text", ["red-cup@drawer", "goal: red-cup at drawer", "Goal: red cup in the drawer",
                                  "red cup on the drawer."])
def test_parse_goal(text: str) -> None:
    assert parse_goal(text, INV) == Goal("red-cup", "cup", "red", "drawer")


@pytest.mark.parametrize("text", ["a red cup please", "purple-cup@drawer", "red-cup@garden"])
def test_parse_goal_rejects(text: str) -> None:
    with pytest.raises(ValueError):
        parse_goal(text, INV)


def test_scene_holds_the_goal_at_its_location() -> None:
    goal = parse_goal("blue-ball@shelf", INV)
    scene = build_scene(goal, INV, 3, np.random.default_rng(4))
    objects = [o for row in scene.objects for o in row]
    assert goal.object in scene.objects_at("shelf") and len(objects) == len(set(objects)) == 9
    assert scene == build_scene(goal, INV, 3, np.random.default_rng(4))


def test_gestures_are_perceived_as_pointing() -> None:
    intent, notes = perceiver()("that one @red-cup")
    assert intent.point_target == "red-cup" and intent.object == "red-cup" and intent.da == "instruct"
    silent, _ = perceiver()("@shelf")
    assert silent.da is None and silent.point_target == "shelf"
    _, notes = perceiver()("there @sofa")
    assert notes and "@sofa" in notes[0]


def test_world_shows_the_best_match_at_the_location() -> None:
    goal = parse_goal("red-cup@drawer", INV)
    world = ChatWorld(build_scene(goal, INV, 3, np.random.default_rng(0)), INV)
    world.tracker.observe_user(perceiver()("the red cup in the drawer")[0])
    done, target, what = world.execute(ACTION_ID["verify_object"])  # the drawer is closed: HEL opens it
    assert (done, target) == (ACTION_ID["search_location"], "drawer") and world.tracker.hyp.object is None
    done, target, what = world.execute(ACTION_ID["verify_object"])
    assert done == ACTION_ID["verify_object"] and target == "red-cup" and "drawer" in what
    assert world.tracker.hyp.object == "red-cup"
    world.execute(ACTION_ID["hand_over"])
    assert world.tracker.hyp.object == "red-cup" and world.tracker.state[2] == 1  # until ELD answers: in hand
    world.tracker.observe_user(perceiver()("no")[0])
    assert world.tracker.state[2] == 2  # refused by ELD's no


def test_scene_without_a_goal_is_seeded() -> None:
    a, b = (build_scene(None, INV, 3, np.random.default_rng(9)) for _ in range(2))
    assert a == b and len({o for row in a.objects for o in row}) == 9


def test_scripted_session_with_rule_policy_succeeds() -> None:
    out = io.StringIO()
    outcome = chat(io.StringIO(SCRIPT), out, RulePolicy(), perceiver(), INV, parse_goal(GOAL, INV))
    text = out.getvalue()
    assert outcome.success and outcome.turns == 4 and outcome.ended_by == "accepted"
    assert "ELD> it is in the drawer" in text and "HEL opens it first" in text  # the drawer was closed
    assert "verify_object: takes the red-cup out of the drawer" in text
    assert "state: O_T=MATCH L=MATCH O=MATCH" in text and "Task complete" in text


def test_without_a_goal_the_session_ends_when_eld_takes_the_object() -> None:
    out = io.StringIO()
    outcome = chat(io.StringIO("the blue ball\nin the shelf\nyes\nyes\nyes\n"), out, RulePolicy(), perceiver(), INV)
    assert (outcome.success, outcome.ended_by, outcome.turns) == (None, "accepted", 4)
    assert re.search(r"\nELD takes the [a-z]+-[a-z]+ after 4 turns\.\n$", out.getvalue())  # no goal: no verdict


def test_a_refused_hand_over_goes_on_and_the_goal_is_never_read() -> None:
    """ELD says no to the object handed over, even to the goal itself: HEL keeps it, believes it wrong
    (O = MISMATCH, from the "no" alone) and the dialogue goes on; an accepted wrong object scores False."""
    goal = parse_goal(GOAL, INV)
    out = io.StringIO()
    outcome = chat(io.StringIO(SCRIPT.replace("yes thanks", "no") + "quit\n"), out, RulePolicy(), perceiver(), INV,
                   goal)
    text = out.getvalue()
    assert "ELD does not take the red-cup: HEL still holds it; O = MISMATCH" in text
    assert "[put_back:" in text and (outcome.success, outcome.ended_by, outcome.turns) == (False, "quit", 5)
    wrong = chat(io.StringIO("I want the blue ball\nit is in the shelf\nyes\nyes\nthanks yes\n"), io.StringIO(),
                 RulePolicy(), perceiver(), INV, goal)
    assert (wrong.success, wrong.ended_by) == (False, "accepted")


def test_scripted_session_with_the_corpus_expert_succeeds() -> None:
    tables = parse_corpus(FIXTURE_RAW, CorpusConfig())
    expert = CorpusExpert.fit(replay_corpus(tables["moves"], tables["tasks"]))
    # (the expert fitted on the regenerated fixture acknowledges a pointing instruct in O_T=MATCH L=MATCH,
    # so the user stays silent while HEL looks instead of pointing)
    lines = ["the red cup", "in the drawer", "", "yes", "yes"]
    out = io.StringIO()
    outcome = chat(io.StringIO("\n".join(lines) + "\n"), out, expert, perceiver(), INV,
                   parse_goal("red-cup@drawer", INV))
    assert outcome.success and outcome.turns == len(lines) - 1  # the last line takes the object
    assert "verify_object: takes the red-cup out of the drawer" in out.getvalue()


def test_session_ends_on_quit_eof_and_turn_limit() -> None:
    goal = parse_goal("red-cup@drawer", INV)
    assert chat(io.StringIO("hello\nquit\n"), io.StringIO(), RulePolicy(), perceiver(), INV, goal).ended_by == "quit"
    assert chat(io.StringIO("hello\n"), io.StringIO(), RulePolicy(), perceiver(), INV, goal).ended_by == "eof"
    limited = chat(io.StringIO("\n" * 5), io.StringIO(), RulePolicy(), perceiver(), INV, goal, max_turns=3)
    assert (limited.ended_by, limited.turns, limited.success) == ("max_turns", 3, False)
    unscored = chat(io.StringIO("hello\n"), io.StringIO(), RulePolicy(), perceiver(), INV)
    assert (unscored.ended_by, unscored.success) == ("eof", None)


def test_illegal_action_is_reported_and_acknowledged() -> None:
    out = io.StringIO()
    chat(io.StringIO("hello\n"), out, Always(ACTION_ID["hand_over"]), perceiver(), INV,
         parse_goal("red-cup@drawer", INV))
    assert "hand_over is illegal" in out.getvalue() and "[acknowledge:" in out.getvalue()


@pytest.fixture(scope="module")
def trained_perception(tmp_path_factory) -> tuple[Path, Path]:
    """A tiny DA classifier trained briefly on the fixture corpus and the inventory lexicon."""
    tmp = tmp_path_factory.mktemp("chat")
    tables = parse_corpus(FIXTURE_RAW, CorpusConfig())
    data = prepare_table(tables["da_examples"][["text", "label"]], "fixture da_examples")
    train_da(data, tmp / "da", DATrainConfig(epochs=4, batch_size=16, patience=0))
    (tmp / "extractor").mkdir()
    Lexicon.from_inventory(INV).save(tmp / "extractor" / "lexicon.json")
    return tmp / "da", tmp / "extractor"


def test_cli_session_with_the_trained_classifier(trained_perception, monkeypatch, capsys) -> None:
    da, extractor = trained_perception
    monkeypatch.setattr("sys.stdin", io.StringIO(SCRIPT))
    assert main(["chat", "--policy", "rule", "--da-model", str(da), "--extractor", str(extractor),
                 "--goal", GOAL]) == 0
    text = capsys.readouterr().out
    assert "ELD takes the red-cup after 4 turns. Task complete." in text and "perceived: da=" in text


def test_cli_runs_without_a_goal_and_refuses_a_bad_one(trained_perception, monkeypatch, capsys) -> None:
    da, extractor = trained_perception
    monkeypatch.setattr("sys.stdin", io.StringIO("I want the red cup\n"))
    assert main(["chat", "--policy", "rule", "--da-model", str(da), "--extractor", str(extractor)]) == 0
    assert "Scene:" in capsys.readouterr().out
    assert main(["chat", "--policy", "rule", "--da-model", str(da), "--extractor", str(extractor),
                 "--goal", "purple-cup@drawer"]) == 2


def test_chat_observation_holds_hels_memory_and_confidence() -> None:
    """The policy sees in chat what it sees in the environment: the drawer opened, the red cup seen
    there, then remembered rejected after a "no"; the words' confidence bucket; silence has none."""
    from corpus_tools.dialogue.features import CONFIDENCE_NAMES, MEMORY_NAMES, ObservationLayout

    layout = ObservationLayout(INV)
    mem = {n: layout.slices["memory"].start + i for i, n in enumerate(MEMORY_NAMES)}
    conf = layout.slices["confidence"]
    world = ChatWorld(build_scene(parse_goal(GOAL, INV), INV, 3, np.random.default_rng(0)), INV)
    sure = Perceiver(keyword_da, ActionExtractor(Lexicon.from_inventory(INV)), INV,
                     confidence=lambda texts: np.full(len(texts), 0.95))
    intent = sure("the red cup in the drawer")[0]
    world.observe(intent)
    obs = world.observation(layout, intent, sure.last_confidence)
    assert obs[conf].tolist() == [0, 0, 0, 1] and CONFIDENCE_NAMES[3] == "conf>=0.9"
    assert obs[mem["mem.opened_here"]] == 0 and obs[mem["mem.candidate_here"]] == 0  # nothing opened yet
    world.execute(ACTION_ID["verify_object"])  # opens the drawer
    obs = world.observation(layout, Intent(), None)
    assert obs[mem["mem.opened_here"]] == 1 and obs[mem["mem.candidate_here"]] == 1 and not obs[conf].any()
    world.execute(ACTION_ID["verify_object"])  # takes the red cup out
    no = sure("no")[0]
    world.observe(no)
    obs = world.observation(layout, no, 0.3)
    assert obs[mem["mem.rejected>=1"]] == 1 and obs[mem["mem.candidate_here"]] == 0 and obs[conf].tolist() == [1, 0, 0, 0]
