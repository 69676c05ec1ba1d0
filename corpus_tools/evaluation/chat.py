"""Play ELD by typing; a trained policy answers as HEL.

Every input line is one ELD act: its words go through the trained DA classifier (--da-model) and
action extractor (--extractor), a gesture is written inline as `@<target>` ("that one @red-cup",
"@drawer"), an empty line is silence, `quit` or `exit` ends. HEL never knows ELD's goal: it acts
on its belief, as in the environment; --goal red-cup@drawer only places that object and scores
the outcome. After each turn the console prints what was perceived, HEL's reply and its belief
(docs/ARCHITECTURE.md, "chat").
"""

from __future__ import annotations

import argparse
import logging
import re
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import numpy as np

from corpus_tools.core.config import Inventory, load_corpus_config
from corpus_tools.core.errors import InputError, terminal_safe
from corpus_tools.core.spec import ACTION_NAMES, STATE_VARS, Intent, Var, confidence_buckets
from corpus_tools.dialogue.belief import (
    ACKNOWLEDGE,
    ASK_LOCATION,
    HAND_OVER,
    PUT_BACK,
    SEARCH_LOCATION,
    VERIFY_LOCATION,
    VERIFY_OBJECT,
    BeliefTracker,
    Goal,
    Scene,
)
from corpus_tools.dialogue.features import ObservationLayout
from corpus_tools.dialogue.hel_text import hel_slots, hel_utterance
from corpus_tools.env.find_task import EnvConfig, action_mask, best_slot, memory_flags, opens_first
from corpus_tools.evaluation.settings import POLICY_SPECS

if TYPE_CHECKING:
    from corpus_tools.perception.extractor import ActionExtractor
    from corpus_tools.policy.policies import Policy

log = logging.getLogger(__name__)

QUIT_WORDS = ("quit", "exit")
#: ELD's acts that take a handed-over object ("yes", "thanks"); anything else leaves it with HEL.
ACCEPTING_DAS = ("reply-y", "acknowledge")
GESTURE = re.compile(r"@([A-Za-z][\w-]*)")
_GOAL = re.compile(r"^\s*(?:goal\s*:?\s*)?(?P<attr>[a-z]+)[-\s]+(?P<type>[a-z]+)\s*(?:@|\bat\b|\bin\b|\bon\b)\s*"
                   r"(?:the\s+)?(?P<loc>[a-z]+)\s*\.?\s*$", re.IGNORECASE)

#: DA classifier: texts -> labels.
Classify = Callable[[Sequence[str]], Sequence[str]]


def parse_goal(text: str, inventory: Inventory) -> Goal:
    """`red-cup@drawer`, `goal: red-cup at drawer` or `red cup in the drawer` -> Goal (ValueError if not)."""
    m = _GOAL.match(text)
    if m is None:
        raise ValueError(f"cannot read a goal from {text.strip()!r}; write e.g. 'goal: red-cup at drawer'")
    attr, type_, loc = (m[g].lower() for g in ("attr", "type", "loc"))
    for value, options, what in ((attr, inventory.attributes, "attribute"), (type_, inventory.types, "type"),
                                 (loc, inventory.locations, "location")):
        if value not in options:
            raise ValueError(f"unknown {what} {value!r} (known: {', '.join(options)})")
    return Goal.from_object(inventory.object_id(attr, type_), loc, inventory)


def build_scene(goal: Goal | None, inventory: Inventory, n_objects: int, rng: np.random.Generator,
                same_type_weight: float = EnvConfig.same_type_weight) -> Scene:
    """`n_objects` objects per location drawn without replacement, positions shuffled; with a
    goal, the goal at its location and goal-type distractors weighted by `same_type_weight`."""
    others = [o for o in inventory.objects if goal is None or o != goal.object]
    n_loc = len(inventory.locations)
    n_goal = 0 if goal is None else 1
    if not 1 <= n_objects or n_loc * n_objects - n_goal > len(others):
        raise ValueError(f"cannot place {n_objects} objects at each of {n_loc} locations")
    weights = np.array([same_type_weight if goal is not None and inventory.split_object(o)[1] == goal.type
                        else 1.0 for o in others])
    picks = list(rng.choice(others, size=n_loc * n_objects - n_goal, replace=False, p=weights / weights.sum()))
    gi = -1 if goal is None else inventory.locations.index(goal.location)
    slots: list[list[str]] = [[str(picks.pop()) for _ in range(n_objects - (i == gi))] for i in range(n_loc)]
    if goal is not None:
        slots[gi].insert(int(rng.integers(n_objects)), goal.object)
    return Scene(tuple(inventory.locations), tuple(tuple(row) for row in slots))


class Perceiver:
    """One typed line -> the perceived Intent: `@target` gestures, DA classifier, action extractor.
    `confidence` (texts -> the classifier's calibrated top-class probability) gives
    `last_confidence`, the confidence of the last line's words (None without it or for silence)."""

    def __init__(self, classify: Classify, extractor: ActionExtractor, inventory: Inventory,
                 confidence: Callable[[Sequence[str]], np.ndarray] | None = None) -> None:
        self.classify = classify
        self.extractor = extractor
        self.inventory = inventory
        self.confidence = confidence
        self.last_confidence: float | None = None

    def __call__(self, line: str) -> tuple[Intent, list[str]]:
        """(intent, notes): the last valid gesture is the pointing; unknown targets give a note."""
        notes: list[str] = []
        point = None
        for target in GESTURE.findall(line):
            if self.inventory.is_target(target):
                point = target
            else:
                notes.append(f"unknown gesture target @{target} ignored (a location or an object id, e.g. "
                             f"@{self.inventory.locations[0]} or @{self.inventory.objects[0]})")
        text = " ".join(GESTURE.sub(" ", line).split())
        self.last_confidence = None
        if not text:
            return Intent(point_target=point), notes
        if self.confidence is not None:
            self.last_confidence = float(self.confidence([text])[0])
        ex = self.extractor.extract(text, point)
        return Intent(da=str(self.classify([text])[0]), type=ex.type, attribute=ex.attribute,
                      location=ex.location, object=ex.object, point_target=point), notes


@dataclass
class ChatWorld:
    """The scene, HEL's belief and what HEL has opened and shown; executes HEL's actions."""

    scene: Scene
    inventory: Inventory
    tracker: BeliefTracker = field(init=False)
    opened: set[str] = field(default_factory=set)
    shown: set[tuple[str, int]] = field(default_factory=set)
    #: HEL's memory: the (location, slot) of the object in hand, those it believes rejected, how
    #: often it asked where
    held: tuple[str, int] | None = None
    rejected: set[tuple[str, int]] = field(default_factory=set)
    asked_location: int = 0

    def __post_init__(self) -> None:
        self.tracker = BeliefTracker(self.inventory)

    def _best_slot(self, location: str) -> int:
        inv, (t, a, _, _) = self.inventory, self.tracker.hyp_codes
        objects = np.array([[inv.objects.index(o) for o in self.scene.objects_at(location)]])
        shown = np.array([[(location, j) in self.shown for j in range(objects.shape[1])]])
        return int(best_slot(objects, shown, np.array([t]), np.array([a]), len(inv.attributes))[0])

    def observe(self, intent: Intent) -> None:
        """ELD's perceived act into the belief; an object in hand turned MISMATCH is remembered rejected."""
        before = self.tracker.state[2]
        self.tracker.observe_user(intent)
        if self.held is not None and self.tracker.state[2] == Var.MISMATCH != before:
            self.rejected.add(self.held)

    def observation(self, layout: ObservationLayout, intent: Intent, confidence: float | None) -> np.ndarray:
        """HEL's observation as the environment builds it: belief and perceived act, HEL's memory
        (`memory_flags`; HEL sees everything in a location it opened) and the confidence bucket."""
        inv, scene = self.inventory, self.scene
        obs = layout.encode(self.tracker.state, intent)
        objects = np.array([[[inv.objects.index(o) for o in scene.objects_at(loc)] for loc in scene.locations]])
        opened = np.array([[loc in self.opened for loc in scene.locations]])
        rejected = np.array([[[(loc, j) in self.rejected for j in range(objects.shape[2])]
                              for loc in scene.locations]])
        obs[layout.slices["memory"]] = memory_flags(np.array([self.tracker.hyp_codes]), objects, opened, rejected,
                                                    opened, np.array([self.asked_location]), len(inv.attributes))[0]
        if confidence is not None and intent.da is not None:
            obs[layout.slices["confidence"].start + int(confidence_buckets(confidence))] = 1.0
        return obs

    def execute(self, action: int) -> tuple[int, str | None, str]:
        """Carry out HEL's (legal) action: (the action carried out, its target, a description of the
        physical part). As in the environment, nothing comes out of a closed location: a
        verify_object with nothing in hand at a location HEL has not opened opens it instead."""
        hyp = self.tracker.hyp
        target: str | None = None
        what = "speaks only"
        closed = bool(opens_first(np.array(action), np.array(-1 if hyp.object is None else 0),
                                  np.array(hyp.location in self.opened)))
        if closed:
            action = SEARCH_LOCATION
        if action == SEARCH_LOCATION:
            given = (self.tracker.state[1] == Var.MATCH or closed) and hyp.location is not None
            target = hyp.location if given else next((x for x in self.scene.locations if x not in self.opened),
                                                     hyp.location or self.scene.locations[0])
            self.opened.add(target)
            what = f"opens the {target}; inside: {', '.join(self.scene.objects_at(target))}"
        elif action == VERIFY_OBJECT:
            if hyp.object is not None:
                target, what = hyp.object, f"shows the {hyp.object} again"
            else:
                slot = self._best_slot(hyp.location)
                target = self.scene.objects_at(hyp.location)[slot]
                self.shown.add((hyp.location, slot))
                self.held = (hyp.location, slot)
                self.opened.add(hyp.location)
                what = f"takes the {target} out of the {hyp.location} and shows it"
        elif action == VERIFY_LOCATION:
            what = f"points at the {hyp.location}"
        elif action == HAND_OVER:
            target, what = hyp.object, f"hands over the {hyp.object}"
        elif action == PUT_BACK:
            what = f"puts the {hyp.object} back"
            self.held = None
        elif action == ASK_LOCATION:
            self.asked_location += 1
        self.tracker.observe_hel(action, target)
        return action, self.tracker.last_target, what


@dataclass(frozen=True)
class ChatOutcome:
    """How a session ended: success (None when no goal was given to score it; else whether ELD took
    the goal), HEL's turns played, and why it stopped (accepted / quit / eof / max_turns)."""

    success: bool | None
    turns: int
    ended_by: str


def _describe(intent: Intent) -> str:
    parts = [f"{k}={v}" for k, v in intent.to_dict().items() if v is not None]
    return " ".join(parts) if parts else "silence"


def _state_line(state: Sequence[int]) -> str:
    return "state: " + " ".join(f"{v}={Var(s).name}" for v, s in zip(STATE_VARS, state, strict=True))


class _Console:
    """Reads lines (echoing them when the input is not a terminal) and prints."""

    def __init__(self, stdin: TextIO, out: TextIO) -> None:
        self.stdin, self.out = stdin, out
        self.interactive = stdin.isatty()

    def print(self, text: str = "") -> None:
        """One line, terminal-safe: user text echoed in it cannot drive the terminal."""
        print(terminal_safe(text), file=self.out, flush=True)

    def read(self, prompt: str) -> str | None:
        if self.interactive:
            self.out.write(prompt)
            self.out.flush()
        line = self.stdin.readline()
        if not line:
            return None
        line = line.rstrip("\r\n")
        if not self.interactive:
            self.print(prompt + line)
        return line


def chat(stdin: TextIO, out: TextIO, policy: Policy, perceive: Perceiver, inventory: Inventory,
         goal: Goal | None = None, *, seed: int = 0, max_turns: int = 20, n_objects: int = 3) -> ChatOutcome:
    """One console session (docs/ARCHITECTURE.md, "chat"); `goal` only places and scores the wanted object."""
    console = _Console(stdin, out)
    rng = np.random.default_rng(seed)
    world = ChatWorld(build_scene(goal, inventory, n_objects, rng), inventory)
    layout = ObservationLayout(inventory)
    text_rng = np.random.default_rng([seed, 1])
    console.print("Scene: " + "; ".join(f"{loc}: {', '.join(objs)}" for loc, objs in
                                        zip(world.scene.locations, world.scene.objects, strict=True)))
    if goal is not None:
        console.print(f"(scored against the goal: the {goal.attribute} {goal.type} in the {goal.location})")
    console.print("Type what ELD says; point with @target (e.g. @drawer, @red-cup); empty line = silence; quit ends.")
    console.print("After a hand-over, a yes or thanks takes the object; anything else leaves it with HEL.")
    handed: str | None = None  # what HEL handed over, until ELD's next act takes or refuses it
    turn = 0  # HEL's turns so far
    while True:
        line = console.read("ELD> ")
        if line is None or line.strip().lower() in QUIT_WORDS:
            console.print("End of input." if line is None else "Bye.")
            return ChatOutcome(False if goal else None, turn, "eof" if line is None else "quit")
        intent, notes = perceive(line)
        for note in notes:
            console.print(f"  ({note})")
        tracker = world.tracker
        world.observe(intent)
        console.print(f"  perceived: {_describe(intent)}")
        state = tracker.state
        if handed is not None:
            if accepts(intent, state):
                success = None if goal is None else handed == goal.object
                verdict = "" if goal is None else " Task complete." if success else " It is not the goal."
                console.print(f"ELD takes the {handed} after {turn} turns.{verdict}")
                return ChatOutcome(success, turn, "accepted")
            console.print(f"  (ELD does not take the {handed}: HEL still holds it; O = {state[2].name})")
            handed = None
        if turn == max_turns:
            break
        obs = world.observation(layout, intent, perceive.last_confidence)
        action = int(policy.act(obs[None], action_mask(state)[None], rng)[0])
        hyp_before = tracker.hyp
        if not action_mask(state)[action]:
            console.print(f"  ({ACTION_NAMES[action]} is illegal in this state: its preconditions fail; "
                          "HEL only acknowledges)")
            action = ACKNOWLEDGE
        done, target, what = world.execute(action)
        turn += 1
        if done != action:
            what = f"{what} (nothing comes out of a closed place: HEL opens it first)"
        utterance = hel_utterance(done, text_rng, **hel_slots(done, hyp_before, target, inventory))
        console.print(f"HEL: {utterance}  [{ACTION_NAMES[action]}: {what}]")
        console.print(f"  {_state_line(tracker.state)}")
        if done == HAND_OVER:
            handed = hyp_before.object  # ELD's next line answers it, also after the last turn
        elif turn == max_turns:
            break
    console.print(f"Turn limit ({max_turns}) reached without an accepted hand-over.")
    return ChatOutcome(False if goal else None, max_turns, "max_turns")


def accepts(intent: Intent, state: Sequence[Var]) -> bool:
    """Whether ELD's act after a hand-over takes the object: a perceived yes or thanks
    (reply-y, acknowledge) that the belief update did not read as a refusal (O stays MATCH)."""
    return intent.da in ACCEPTING_DAS and state[2] == Var.MATCH


# --------------------------------------------------------------------------- CLI

def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", required=True, help=f"HEL policy spec: {POLICY_SPECS}")
    parser.add_argument("--da-model", required=True, type=Path, help="DA classifier folder (train-da)")
    parser.add_argument("--extractor", required=True, type=Path,
                        help="action extractor folder (extract, holding lexicon.json) or a lexicon.json")
    parser.add_argument("--goal", help="optional: place ELD's goal, e.g. red-cup@drawer, and score the outcome")
    parser.add_argument("--seed", type=int, default=0, help="scene and phrasing seed (default: %(default)s)")
    parser.add_argument("--max-turns", type=int, default=EnvConfig().turn_limit,
                        help="turn limit (default: the reward's M, %(default)s)")
    parser.add_argument("--objects", type=int, default=EnvConfig.n_objects,
                        help="objects per location (default: %(default)s)")


def load_extractor(path: Path) -> ActionExtractor:
    from corpus_tools.perception.extractor import ActionExtractor, Lexicon

    return ActionExtractor(Lexicon.load(path / "lexicon.json" if path.is_dir() else path))


def run(args: argparse.Namespace) -> int:
    from corpus_tools.perception.classifier import DAClassifier
    from corpus_tools.policy.policies import load_policy

    inventory = load_corpus_config(args.config).inventory
    goal = None
    if args.goal is not None:
        try:
            goal = parse_goal(args.goal, inventory)
        except ValueError as exc:
            raise InputError("--goal", str(exc)) from None
    if args.max_turns < 1:
        raise InputError("--max-turns", "must be >= 1")
    try:
        EnvConfig(n_objects=args.objects).check(inventory)
    except ValueError as exc:
        raise InputError("--objects", str(exc)) from None
    policy = load_policy(args.policy, ObservationLayout(inventory))
    classifier = DAClassifier.load(args.da_model)
    perceive = Perceiver(classifier.predict, load_extractor(args.extractor), inventory,
                         confidence=lambda texts: classifier.predict_with_confidence(texts)[1])
    outcome = chat(sys.stdin, sys.stdout, policy, perceive, inventory, goal, seed=args.seed,
                   max_turns=args.max_turns, n_objects=args.objects)
    verdict = {True: "success", False: "no success", None: "not scored (no --goal)"}[outcome.success]
    log.info("chat: %s after %d turns (%s) with %s", verdict, outcome.turns, outcome.ended_by, args.policy)
    return 0
