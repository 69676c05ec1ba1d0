"""Generate a synthetic Find-task corpus (ELD asks HEL for an object) as ELAN .eaf files.

The real corpus is not public, so this stage writes annotation files in the
project's raw convention (tiers `{speaker}-utt/-da/-ref/-point/-ho` and
`task`) from a seeded generative model of the interaction. It is a model of
people, not of templates: ELD may know where the object is or only guess
(wrong guesses get corrected after HEL looks), either side may take the
initiative, HEL mishears or guesses a colour and gets corrected, words vary
(synonyms, fillers, false starts, repairs, ellipsis, deixis with pointing),
and the same words carry different dialogue acts in different contexts, with
a configurable rate of annotation noise. Each session draws from numpy
Generators seeded from (seed, session index), so the same seed and
configuration give byte-identical files. Besides the files the stage writes `synth_report.json` with the
corpus statistics the design calibrates against; `generate_corpus` returns
the ground truth in memory for tests.

Annotation rule of the `{speaker}-ref` tier (`annotate_referents`, applied to
every utterance): a referent is annotated only when the move itself shows it.
1. The words name it: the inventory word or a synonym ("mug" -> type=cup),
   negated or not ("it's not on the shelf" refers to the shelf).
2. The speaker points during the utterance: the pointed location, or the
   pointed object's type and colour, unless the words name another value for
   one of those slots. A pointing gesture is communicative, so it is annotated
   with or without a deictic word ("the other one" + pointing at red-cup).
3. A deictic word (this, that, these, those, here, there) with no pointing is
   resolved by the target of the speaker's own H-O action in the same move
   ("it's in here" while opening the drawer; "here you go" while handing over
   the red cup). An H-O action without a deictic word adds nothing.
Nothing comes from the conversation: a bare "there" / "in there" / "here"
with no gesture of the speaker ("yes in there", "is it there?", "it should
be there, the white plate" about the place HEL just searched) gets no
location, even though the listener resolves it from the context. A move
without words (a silent gesture) has no ref annotation; `object=` is written
whenever both type and colour are annotated.

    corpus-tools synth --out DIR [--sessions N --seed S | --preset fixture|paper] [--config YAML]
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import time
import uuid
from collections import Counter
from dataclasses import dataclass, field, fields, replace
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from tqdm import tqdm

from corpus_tools import __version__
from corpus_tools.core.config import (
    CorpusConfig,
    Inventory,
    TierNames,
    load_corpus_config,
    load_yaml,
    section_from_dict,
)
from corpus_tools.core.errors import InputError
from corpus_tools.core.spec import ACTION_ID, ACTION_NAMES
from corpus_tools.core.tables import staged_dir
from corpus_tools.corpus.anvil import AnvilMapping, load_anvil_mapping
from corpus_tools.corpus.anvil_writer import render_anvil
from corpus_tools.corpus.eaf_writer import (
    AlignedAnnotation,
    EafDocument,
    LinguisticType,
    RefAnnotation,
    Tier,
    render_eaf,
)

log = logging.getLogger(__name__)

#: Keys of the `{speaker}-ref` tier, in the order they are written (`type=cup color=red location=drawer`).
REF_KEYS = ("type", "color", "location", "object")
DEFAULT_SEED = 20250
ELD, HEL = "ELD", "HEL"

# ----------------------------------------------------------------------------- configuration


@dataclass(frozen=True)
class SynthConfig:
    """Parameters of the generative model (the `synth:` section of a config file).

    Probabilities are per opportunity (e.g. `p_mishear` per ELD utterance that
    carries a slot). Ranges are inclusive (lo, hi) pairs. The defaults are the
    `paper` preset, calibrated against docs/ARCHITECTURE.md ("Calibration of the synthetic corpus") (about 7,600 DA-labelled
    utterances, 10-16 moves per task, 15-30 % misunderstood tasks, a few
    percent unsuccessful, a TF-IDF text classifier at 80-93 %).
    """

    n_sessions: int = 78                 # recording sessions (one .eaf each)
    tasks_per_session: tuple[int, int] = (6, 11)
    objects_per_location: tuple[int, int] = (3, 5)
    #: shares of ELD's opening request: (type only, location only, type and location, neither)
    opening_mix: tuple[float, float, float, float] = (0.44, 0.08, 0.28, 0.20)
    p_attr_with_type: float = 0.6        # ELD names the colour whenever naming the type
    p_eld_knows: float = 0.55            # ELD knows the location (else guesses)
    p_guess_right: float = 0.45          # a guess (first or later) hits the true location
    p_dont_know: float = 0.3             # a guessing ELD asked "where" first says "I don't know"
    p_mishear: float = 0.13              # HEL takes one slot of an ELD utterance for another value
    p_hel_guess_colour: float = 0.6      # HEL, lacking the colour, takes one out instead of asking
    p_hel_ask_location: float = 0.75     # HEL, lacking the location, asks "where" instead of searching
    p_verify_location: float = 0.18      # HEL points at the location and checks before opening
    p_verify_type: float = 0.12          # HEL checks the type before searching ("a cup?")
    p_hel_ack: float = 0.35              # HEL acknowledges new information ("okay")
    p_give_up: float = 0.12              # ELD gives up after a failed search of a guessed place
    p_give_up_repair: float = 0.04       # ELD gives up after rejecting a shown object
    p_eld_ready: float = 0.55            # ELD starts a task with "okay"/"alright" (ready)
    p_eld_point: float = 0.3             # ELD points (with deixis) when naming a location or object
    p_eld_ho: float = 0.03               # ELD opens the location herself ("it's in here")
    p_eld_query: float = 0.08            # ELD asks while HEL searches ("do you see it?")
    p_filler: float = 0.16               # an utterance gets a filler (uh, um, well)
    p_disfluency: float = 0.08           # an utterance gets a repetition or false start
    p_repair: float = 0.05               # a colour repair "the red- the blue one"
    p_synonym: float = 0.25              # a synonym (mug, cupboard) instead of the inventory word
    da_noise: float = 0.035              # annotation noise: label swapped for a plausible neighbour
    words_per_second: float = 2.5
    pause_s: tuple[float, float] = (0.2, 1.5)
    ho_duration_s: tuple[float, float] = (1.0, 3.0)
    point_duration_s: tuple[float, float] = (0.5, 1.5)
    task_gap_s: tuple[float, float] = (2.0, 6.0)
    max_moves_per_task: int = 60         # ELD gives up when a task runs this long
    surface_locations: tuple[str, ...] = ("shelf", "rack", "table", "counter")  # "on the", not "in the"

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name.startswith("p_") or f.name == "da_noise":
                if not 0.0 <= value <= 1.0:
                    raise ValueError(f"{f.name} must be in [0, 1], got {value}")
            elif isinstance(value, tuple) and f.name not in ("opening_mix", "surface_locations"):
                if len(value) != 2 or value[0] > value[1] or value[0] < 0:
                    raise ValueError(f"{f.name} must be a (lo, hi) pair with 0 <= lo <= hi, got {value}")
        if len(self.opening_mix) != 4 or min(self.opening_mix) < 0 or sum(self.opening_mix) <= 0:
            raise ValueError("opening_mix needs 4 non-negative weights")
        if self.n_sessions < 1 or self.tasks_per_session[0] < 1 or self.objects_per_location[0] < 1:
            raise ValueError("n_sessions, tasks_per_session and objects_per_location must be >= 1")
        if self.words_per_second <= 0 or self.max_moves_per_task < 12:
            raise ValueError("words_per_second must be > 0 and max_moves_per_task >= 12")


#: Named parameter sets. `fixture` is tiny and raises rare phenomena so each occurs at least once.
PRESETS: dict[str, SynthConfig] = {
    "paper": SynthConfig(),
    "fixture": SynthConfig(n_sessions=5, tasks_per_session=(4, 6), p_give_up=0.35, p_give_up_repair=0.1,
                           p_eld_ho=0.12, p_mishear=0.2, p_hel_guess_colour=0.8, p_eld_query=0.15,
                           p_disfluency=0.15, p_repair=0.12, da_noise=0.05),
}


def synth_config_from_dict(data: Mapping[str, Any], base: SynthConfig, source: str) -> SynthConfig:
    """Override `base` with the keys of a `synth:` config section (lists become tuples)."""
    return section_from_dict(SynthConfig, data, source, base=base, section="synth")


# ----------------------------------------------------------------------------- ground truth


@dataclass(frozen=True)
class Move:
    """One move: an utterance of one speaker with the gestures/actions overlapping it, or a lone gesture.

    `da` is the annotated label (after annotation noise), `da_clean` the label
    the generator meant. `refs` are the gold referents (REF_KEYS, by the annotation rule),
    `hel_action` the spec.HEL_ACTIONS id a HEL move was generated as.
    """

    speaker: str
    start_ms: int
    end_ms: int
    text: str | None = None
    da: str | None = None
    da_clean: str | None = None
    refs: Mapping[str, str] = field(default_factory=dict)
    point: str | None = None
    ho_action: str | None = None
    ho_target: str | None = None
    utt_span: tuple[int, int] | None = None
    point_span: tuple[int, int] | None = None
    ho_span: tuple[int, int] | None = None
    hel_action: int | None = None
    features: tuple[str, ...] = ()

    @property
    def ref_value(self) -> str | None:
        """The `{speaker}-ref` annotation value, or None when the utterance names nothing."""
        parts = [f"{k}={self.refs[k]}" for k in REF_KEYS if k in self.refs]
        return " ".join(parts) or None

    @property
    def ho_value(self) -> str | None:
        return f"{self.ho_action} {self.ho_target}" if self.ho_action else None


@dataclass(frozen=True)
class Task:
    """One Find episode and what happened in it."""

    task_id: int
    target_object: str
    target_type: str
    target_attribute: str
    target_location: str
    start_ms: int
    end_ms: int
    success: bool
    moves: tuple[Move, ...]
    eld_knows_location: bool
    opening: str               # type_only | location_only | both | neither
    misunderstanding: bool     # HEL acted on a wrong hypothesis and ELD corrected it
    wrong_guesses: int         # places ELD named that turned out wrong

    @property
    def value(self) -> str:
        return f"find {self.target_object} at {self.target_location}"


@dataclass(frozen=True)
class Session:
    """One recording session: a scene (objects per location) and its tasks."""

    session_id: str
    seed: int
    date: str
    scene: Mapping[str, tuple[str, ...]]
    tasks: tuple[Task, ...]

    @property
    def moves(self) -> tuple[Move, ...]:
        return tuple(m for t in self.tasks for m in t.moves)


# ----------------------------------------------------------------------------- phrasing

#: A phrase: (template, dialogue act or tuple of acts annotators split between).
Phrase = tuple[str, "str | tuple[str, ...]"]

ELD_READY = ("okay", "alright", "okay so", "so", "now", "right", "okay now", "alright then", "next",
             "okay um", "well okay", "and now")
ELD_OPEN_OBJECT: tuple[Phrase, ...] = (
    ("can you get me {np}", "instruct"), ("could you bring me {np}", "instruct"),
    ("get me {np} please", "instruct"), ("would you find {np} for me", "instruct"),
    ("can you find {np}", "instruct"), ("I'd like {np}", ("instruct", "explain")),
    ("I need {np}", ("instruct", "explain")), ("I want {np}", "instruct"),
    ("I'm looking for {np}", ("explain", "instruct")), ("bring me {np}", "instruct"),
    ("could I have {np}", "instruct"), ("I'd like to have {np} please", "instruct"),
    ("can you give me {np}", "instruct"), ("I need you to find {np}", "instruct"),
)
ELD_LOC_SUFFIX = ("from {locn}", "{loc}", ", it's {loc}", ", the one {loc}", "out of {locn}")
ELD_LOC_SUFFIX_GUESS = (", I think it's {loc}", ", maybe {loc}", ", it should be {loc}",
                        "from {locn} I think", ", probably {loc}")
ELD_OPEN_LOC_ONLY: tuple[Phrase, ...] = (
    ("can you get me something from {locn}", "instruct"), ("could you look {loc} for me", "instruct"),
    ("there's something {loc} I need", "explain"), ("I need something from {locn}", ("instruct", "explain")),
    ("can you open {locn}", "instruct"), ("check {locn} for me", "instruct"),
    ("would you get something out of {locn}", "instruct"),
)
ELD_OPEN_NEITHER: tuple[Phrase, ...] = (
    ("can you help me find something", "instruct"), ("I need something", ("explain", "instruct")),
    ("could you get something for me", "instruct"), ("I'm looking for something", "explain"),
    ("can you help me", "instruct"), ("I lost something", "explain"),
    ("would you help me look for something", "instruct"), ("I want you to get me something", "instruct"),
)
ELD_GIVE_OBJECT = ("{np}", "{np}", "{np} please", "I want {np}", "it's {np}", "I'd like {np}", "um {np}",
                   "{np}, I need {np}", "just {np}", "oh {np}")
ELD_GIVE_ATTR = ("{one}", "{one}", "{attr}", "{one} please", "it's {attr}", "the {attr}", "{attr} one",
                 "{one} I think")
ELD_CLARIFY_ATTR = ("{one}", "{one}", "{one} I mean", "I mean {one}", "the {attr}", "{one} please")
ELD_GIVE_LOC = ("{loc}", "{loc}", "it's {loc}", "{locn}", "it's {loc} I think", "should be {loc}",
                "I put it {loc}", "look {loc}", "{loc} there")
ELD_GIVE_LOC_GUESS = ("I think it's {loc}", "maybe {loc}", "probably {loc}", "try {locn}", "{loc} maybe",
                      "I guess {loc}", "it might be {loc}")
ELD_DONT_KNOW: tuple[Phrase, ...] = (
    ("I don't know", ("reply-w", "explain")), ("I'm not sure", ("reply-w", "explain")),
    ("I don't remember", ("reply-w", "explain")), ("no idea", "reply-w"),
    ("I forgot where I put it", "explain"), ("hmm I don't know", "reply-w"),
)
ELD_DEICTIC_LOC = ("over there", "in there", "there", "that one over there", "right there")
ELD_DEICTIC_OBJ = ("that one", "that one there", "this one", "the one there", "that")
ELD_YES = ("yes", "yeah", "yes that's it", "that's the one", "uh-huh", "yep", "yes please", "that's it",
           "yeah that one", "right", "okay", "mhm", "yes yes")
ELD_YES_LOC = ("yes", "yeah", "yes in there", "that's right", "uh-huh", "yep", "right", "mhm")
ELD_NO = ("no", "nope", "no not that one", "no that's not it", "not that", "no no", "hmm no")
ELD_NO_LOC = ("no", "no not there", "nope", "not there", "no no")
ELD_NO_CORRECT = ("no, {x}", "no {x}", "no no {x}", "no, I said {x}", "not that one, {x}", "no I mean {x}")
ELD_THANKS = ("thank you", "thanks", "great thank you", "thank you very much", "oh good thanks", "perfect",
              "thank you dear", "lovely thanks")
ELD_ACK = ("okay", "alright", "yeah", "mhm", "good", "okay good", "uh-huh", "right")
ELD_REGUESS: tuple[Phrase, ...] = (
    ("maybe it's {loc} then", "explain"), ("try {locn}", "instruct"), ("then it must be {loc}", "explain"),
    ("oh maybe I put it {loc}", "explain"), ("look {loc}", "instruct"), ("hmm try {locn} then", "instruct"),
    ("could be {loc}", "explain"), ("then {loc}", ("instruct", "explain")),
)
ELD_TELL_LOC: tuple[Phrase, ...] = (
    ("it's {loc}", "explain"), ("oh it's {loc}", "explain"), ("no it's {loc}", "explain"),
    ("it's not there, it's {loc}", "explain"), ("check {locn}", "instruct"), ("look {loc}", "instruct"),
)
ELD_GIVE_UP: tuple[Phrase, ...] = (
    ("never mind, forget it", "instruct"), ("oh forget it", "instruct"), ("never mind", "instruct"),
    ("it doesn't matter, leave it", "explain"), ("let's forget it", "instruct"),
    ("forget about it, it's not important", "explain"),
)
ELD_QUERY_YN = ("do you see it?", "did you find it?", "is it there?", "can you see it?", "anything?",
                "is it in there?", "have you got it?")
ELD_QUERY_W = ("what's in there?", "what do you see?", "what else is there?", "what have you got there?",
               "what's there?")
ELD_ALIGN = ("you see it?", "okay?", "got it?", "you know which one?", "see?", "alright?")
ELD_CHECK = ("is that {one}?", "that's {np}, right?", "is that {np}?", "that's {one}?", "the {attr}?")
ELD_CLARIFY_OTHER = ("the other one", "the other one there", "that other one", "the one next to it")
ELD_OPEN_SELF = ("it's in here", "here, look", "in here", "it's right here", "look in here")

HEL_READY = ("okay", "alright", "so", "okay then", "alright then", "right")
HEL_ASK_OBJECT: tuple[Phrase, ...] = (
    ("what are you looking for?", "query-w"), ("what do you need?", "query-w"),
    ("what can I get you?", "query-w"), ("what is it?", "query-w"), ("what would you like?", "query-w"),
    ("what should I get?", "query-w"), ("what do you want me to get?", "query-w"),
    ("okay what is it you need?", "query-w"), ("sure, what is it?", "query-w"),
    ("what are we looking for?", "query-w"),
)
HEL_ASK_ATTR = ("which one?", "which colour?", "what colour is it?", "which {type}?", "what colour?",
                "which one do you want?", "what colour {type}?", "the what?")
HEL_ASK_LOC = ("where is it?", "where should I look?", "where do you keep it?", "and where is that?",
               "where would it be?", "where did you put it?", "okay where?", "where can I find it?",
               "where is the {type}?", "and where?", "where do I look?")
HEL_ASK_LOC_AGAIN = ("where else?", "where else could it be?", "where else should I look?",
                     "so where is it then?", "where else do you keep it?")
HEL_VERIFY_TYPE: tuple[Phrase, ...] = (
    ("{np}?", "check"), ("{np}, right?", "check"), ("you want {np}?", "query-yn"), ("so {np}?", "check"),
    ("did you say {np}?", "query-yn"), ("{np} you said?", "check"), ("you mean {np}?", "check"),
)
HEL_VERIFY_LOC: tuple[Phrase, ...] = (
    ("in here?", "check"), ("this one?", "check"), ("in there?", "check"), ("{locn}?", "check"),
    ("is it in here?", "query-yn"), ("here?", ("check", "align")), ("this {locw}?", "check"),
    ("you mean here?", "align"), ("{loc}?", "check"), ("is it {loc}?", "query-yn"), ("here, right?", "align"),
    ("this one, you mean?", "align"), ("over here?", ("check", "align")), ("you mean this {locw}?", "align"),
)
HEL_OPEN_TALK: tuple[Phrase, ...] = (
    ("let me look", "explain"), ("let's see", "explain"), ("I'll check {locn}", "explain"),
    ("let me check in here", "explain"), ("okay let's see", ("explain", "acknowledge")),
    ("I'll look {loc}", "explain"), ("okay", "acknowledge"), ("alright", "acknowledge"),
    ("let me see {loc}", "explain"), ("let's have a look", "explain"),
)
HEL_NOT_HERE: tuple[Phrase, ...] = (
    ("it's not here", "explain"), ("I don't see it", "explain"), ("there's no {type} in here", "explain"),
    ("nothing here", "explain"), ("hmm no it's not in here", "explain"), ("I can't find it", "explain"),
    ("no {type} here", "explain"), ("it's not {loc}", "explain"), ("no, not here", ("explain", "reply-n")),
)
HEL_SHOW_PLAIN: tuple[Phrase, ...] = (
    ("this one?", ("query-yn", "check")), ("is it this one?", "query-yn"), ("this?", ("query-yn", "check")),
    ("how about this one?", "query-yn"), ("is this it?", "query-yn"), ("this one here?", ("query-yn", "check")),
    ("you mean this one?", "check"), ("like this?", "query-yn"),
)
HEL_SHOW_NAMED: tuple[Phrase, ...] = (
    ("{np}?", "check"), ("is this {np}?", "query-yn"), ("this {type}?", "check"),
    ("is it this {attr} one?", "query-yn"), ("{one}?", "check"),
)
HEL_TAKEOUT_TALK: tuple[Phrase, ...] = (
    ("let's see", "explain"), ("here's {a_np}", "explain"), ("I've got {a_np}", "explain"),
    ("there's one", "explain"), ("okay there", "explain"), ("let me get it", "explain"),
)
HEL_HANDOVER: tuple[Phrase, ...] = (
    ("here you go", ("acknowledge", "explain")), ("here you are", "acknowledge"),
    ("there you go", "acknowledge"), ("here it is", "explain"), ("here", "acknowledge"),
    ("here's your {type}", "explain"),
)
HEL_PUTBACK: tuple[Phrase, ...] = (
    ("sorry", "acknowledge"), ("oh okay", "acknowledge"), ("oh sorry", "acknowledge"),
    ("I'll put it back", "explain"), ("okay not this one", "acknowledge"), ("alright", "acknowledge"),
)
HEL_ACK = ("okay", "alright", "sure", "got it", "mhm", "okay {np}", "all right", "okay sure", "uh-huh")
HEL_WELCOME = ("you're welcome", "no problem", "sure", "my pleasure", "you're welcome dear", "anytime")
HEL_YES = ("yes", "yeah", "yes I see it", "yep", "got it", "uh-huh")
HEL_NOT_YET = ("not yet", "no", "no not yet", "hmm no", "nope", "not yet, wait")
HEL_DESCRIBE = ("there's {a_np}", "I see {a_np}", "there are some things here, {a_np}", "{a_np} and some other "
                "things", "just {a_np}")
HEL_SORRY = ("okay, sorry", "alright, sorry about that", "okay", "sorry I couldn't find it", "oh okay")

FILLERS = ("uh", "um", "well", "hmm", "so", "oh", "er")

#: Plausible neighbours for annotation noise (an annotator's likely confusions).
DA_NEIGHBOURS: dict[str, tuple[str, ...]] = {
    "instruct": ("explain",), "explain": ("instruct", "clarify"), "check": ("query-yn", "align"),
    "align": ("check", "query-yn"), "query-yn": ("check", "align"), "query-w": ("query-yn",),
    "acknowledge": ("ready", "reply-y"), "reply-y": ("acknowledge",), "reply-n": ("explain", "clarify"),
    "reply-w": ("clarify", "explain"), "clarify": ("reply-w", "explain"), "ready": ("acknowledge",),
}


@dataclass
class _Act:
    """A move before timing: who does what."""

    speaker: str
    text: str | None = None
    da: str | None = None
    refs: dict[str, str] = field(default_factory=dict)
    point: str | None = None
    ho: tuple[str, str] | None = None
    hel_action: int | None = None
    features: tuple[str, ...] = ()


class _Talk:
    """Turns a phrase template and referents into a transcribed utterance with human variation."""

    def __init__(self, rng: np.random.Generator, cfg: SynthConfig, inv: Inventory) -> None:
        self.rng, self.cfg, self.inv = rng, cfg, inv

    def pick(self, seq: Sequence[Any]) -> Any:
        return seq[int(self.rng.integers(len(seq)))]

    def chance(self, p: float) -> bool:
        return bool(self.rng.random() < p)

    def word(self, canonical: str, feats: list[str]) -> str:
        syn = self.inv.synonyms.get(canonical, ())
        if syn and self.chance(self.cfg.p_synonym):
            feats.append("synonym")
            return self.pick(syn)
        return canonical

    def locn(self, loc: str, feats: list[str]) -> str:
        return "the " + self.word(loc, feats)

    def loc(self, loc: str, feats: list[str]) -> str:
        w = self.word(loc, feats)
        prep = "on" if loc in self.cfg.surface_locations or w in self.cfg.surface_locations else "in"
        return f"{prep} the {w}"

    def np(self, type_: str | None, attr: str | None, feats: list[str], speaker: str, det: str | None = None) -> str:
        """Noun phrase for an object: 'the red cup', 'my mug', 'the blue one' (+ colour repair for ELD)."""
        det = det or self.pick(("the", "the", "the", "my", "that") if speaker == ELD else ("the", "the", "a"))
        head = self.word(type_, feats) if type_ else "one"
        if attr is None:
            return f"{det} {head}"
        if speaker == ELD and self.chance(self.cfg.p_repair):
            wrong = self.pick([a for a in self.inv.attributes if a != attr])
            feats.append("repair")
            return f"{det} {wrong}- {det} {attr} {head}"
        return f"{det} {attr} {head}"

    def finish(self, text: str, feats: list[str], speaker: str) -> str:
        """Add a filler (uh, um, well) or a disfluency (repetition, false start) now and then."""
        words = text.replace(" ,", ",").split()
        if len(words) > 1 and self.chance(self.cfg.p_filler):
            feats.append("filler")
            dets = [i for i, w in enumerate(words) if i > 0 and w in ("the", "a", "my", "that")]
            if dets and self.chance(0.4):   # hesitation before the noun phrase: "the uh red cup" / "uh the"
                words.insert(self.pick(dets), self.pick(("uh", "um")))
            else:
                words.insert(0, self.pick(FILLERS) + ("," if self.chance(0.3) else ""))
        elif len(words) > 2 and self.chance(self.cfg.p_disfluency):
            i = int(self.rng.integers(0, len(words) - 1))
            if self.chance(0.5) and words[i].isalpha():
                feats.append("repetition")
                words.insert(i, words[i])
            elif words[0] in ("can", "could", "would"):   # "could you- can you get me..."
                feats.append("false_start")
                words.insert(0, self.pick([m for m in ("can", "could", "would") if m != words[0]]) + " you-")
            elif words[0].isalpha():                       # "get- get me the cup", "where- where is it"
                feats.append("false_start")
                words.insert(0, words[0][:max(1, len(words[0]) - int(self.rng.integers(0, 3)))] + "-")
        return " ".join(words)


def _phrase(talk: _Talk, bank: Sequence[Phrase]) -> tuple[str, str]:
    """Pick a phrase; where annotators split on it, the first act is the usual label (80 %)."""
    template, da = talk.pick(bank)
    if isinstance(da, str):
        return template, da
    return template, da[0] if talk.chance(0.8) else talk.pick(da[1:])


def _slots(type_: str | None = None, attr: str | None = None, loc: str | None = None) -> dict[str, str]:
    """The referents a speaker means (`annotate_referents` decides which of them are annotated)."""
    refs: dict[str, str] = {}
    if type_:
        refs["type"] = type_
    if attr:
        refs["color"] = attr
    if loc:
        refs["location"] = loc
    return refs


#: Words that refer only through a gesture or the context (rule 3 of the module docstring).
DEICTIC_WORDS = frozenset({"this", "that", "these", "those", "here", "there"})


def _words(text: str) -> list[str]:
    """Lower-case letter runs: "there's" -> there, s; "red-" -> red."""
    return re.findall(r"[a-z]+", text.lower())


def _target_slots(target: str | None, inv: Inventory) -> dict[str, str]:
    """Slots a gesture target shows: a location id, or an object id's type and colour."""
    if target is None:
        return {}
    if target in inv.locations:
        return {"location": target}
    attr, type_ = inv.split_object(target) or (None, None)
    return _slots(type_, attr)


def annotate_referents(text: str, meant: Mapping[str, str], point: str | None, ho_target: str | None,
                       inv: Inventory) -> dict[str, str]:
    """The `{speaker}-ref` annotation of one utterance under the module docstring's rule.

    `meant` holds what the speaker means; a meant value is annotated when the
    words name it, the speaker's pointing adds what it shows (unless the words
    name another value for a slot it shows), and a deictic word without
    pointing takes the target of the speaker's own H-O action.
    """
    words = _words(text)
    joined = f" {' '.join(words)} "
    named = {k: v for k, v in meant.items()
             if any(f" {' '.join(_words(w))} " in joined for w in (v, *inv.synonyms.get(v, ())))}
    gesture = _target_slots(point, inv) if point is not None else (
        _target_slots(ho_target, inv) if DEICTIC_WORDS.intersection(words) else {})
    refs = {**gesture, **named} if all(named.get(k, v) == v for k, v in gesture.items()) else named
    if "type" in refs and "color" in refs:
        refs["object"] = inv.object_id(refs["color"], refs["type"])
    return {k: refs[k] for k in REF_KEYS if k in refs}


# ----------------------------------------------------------------------------- the dialogue model


@dataclass
class _Hel:
    """HEL's hypotheses (what HEL believes; may be wrong after mishearing)."""

    type_hyp: str | None = None
    attr_hyp: str | None = None
    loc_hyp: str | None = None
    open_loc: str | None = None
    obj: str | None = None
    searched: list[str] = field(default_factory=list)
    rejected: list[str] = field(default_factory=list)
    verified_loc: bool = False
    verified_type: bool = False


class _TaskSim:
    """Plays one Find task between ELD (knows the goal, maybe not the place) and HEL (a sensible helper).

    HEL acts on what it heard (`_Hel`), which can be wrong; ELD reacts to what
    HEL says and does, from what ELD knows (goal, believed location). `pending`
    names the HEL act ELD is reacting to.
    """

    def __init__(self, talk: _Talk, inv: Inventory, scene: Mapping[str, list[str]], target: str,
                 location: str) -> None:
        self.t, self.cfg, self.inv, self.scene = talk, talk.cfg, inv, scene
        self.attr, self.type = inv.split_object(target)  # type: ignore[misc]
        self.target, self.location = target, location
        self.knows = talk.chance(self.cfg.p_eld_knows)
        self.belief: str | None = location if self.knows else None
        self.stated_loc: str | None = None
        self.excluded: list[str] = []
        self.told_type = self.told_attr = False
        self.dont_know = False
        self.h = _Hel()
        self.acts: list[_Act] = []
        self.pending = "request"
        self.verdict: str | None = None
        self.done = self.success = self.misunderstanding = False
        self.wrong_guesses = 0
        self.opening = "neither"

    # -- helpers ---------------------------------------------------------------------------------

    def _say(self, speaker: str, template: str, da: str | None = None, refs: Mapping[str, str] | None = None,
             feats: list[str] | None = None, point: str | None = None, ho: tuple[str, str] | None = None,
             action: str | None = None, **fill: Any) -> _Act:
        """Append one move; `refs` are the meant referents, the act keeps the annotated ones.

        Fill values may be callables, evaluated only when the template uses them.
        """
        feats = [] if feats is None else feats
        values = {k: (v() if callable(v) else v) for k, v in fill.items() if "{" + k + "}" in template}
        text = self.t.finish(template.format(**values), feats, speaker) if template else None
        gold = annotate_referents(text, refs or {}, point, ho[1] if ho else None, self.inv) if text else {}
        act = _Act(speaker, text, da if text else None, gold, point, ho,
                   ACTION_ID[action] if action else None, tuple(sorted(set(feats))))
        self.acts.append(act)
        return act

    def _silent(self, speaker: str, action: str | None = None, point: str | None = None,
                ho: tuple[str, str] | None = None) -> None:
        self._say(speaker, "", point=point, ho=ho, action=action)

    def _close(self, loc: str) -> None:
        """A silent close; right after a put-back it is part of the put-back."""
        prev = self.acts[-1] if self.acts else None
        after_put_back = prev is not None and prev.speaker == HEL and prev.ho is not None and prev.ho[0] == "put-back"
        self._silent(HEL, "put_back" if after_put_back else "acknowledge", ho=("close", loc))

    def _word(self, canonical: str, feats: list[str]) -> Any:
        return lambda: self.t.word(canonical, feats)

    def _guess(self) -> str:
        """A guessing ELD names a place not yet excluded: the true one with p_guess_right."""
        options = [loc for loc in self.inv.locations if loc not in self.excluded]
        wrong = [loc for loc in options if loc != self.location]
        if not wrong or self.t.chance(self.cfg.p_guess_right):
            return self.location
        return self.t.pick(wrong)

    def _mishear(self, refs: Mapping[str, str]) -> dict[str, str]:
        """What HEL takes in: with p_mishear one slot becomes another inventory value."""
        heard = dict(refs)
        keys = [k for k in ("type", "color", "location") if k in heard]
        if not keys or not self.t.chance(self.cfg.p_mishear):
            return heard
        key = self.t.pick(keys)
        pool = {"type": self.inv.types, "color": self.inv.attributes, "location": self.inv.locations}[key]
        heard[key] = self.t.pick([v for v in pool if v != heard[key]])
        return heard

    def _hear(self, refs: Mapping[str, str], point: str | None = None) -> None:
        """Update HEL's hypotheses from an ELD move (speech possibly misheard, pointing seen correctly)."""
        heard = self._mishear(refs)
        if point is not None:
            split = self.inv.split_object(point)
            if split:
                heard["color"], heard["type"] = split
            else:
                heard["location"] = point
        h = self.h
        if "type" in heard:
            h.verified_type = h.verified_type and heard["type"] == h.type_hyp
            h.type_hyp = heard["type"]
        if "color" in heard:
            h.attr_hyp = heard["color"]
        if "location" in heard and heard["location"] != h.loc_hyp:
            h.loc_hyp, h.verified_loc = heard["location"], False

    def _tell_location(self, loc: str) -> None:
        self.stated_loc = self.belief = loc
        self.dont_know = False

    def _visible_goal(self) -> bool:
        return self.h.open_loc == self.location and self.target in self.scene[self.location]

    def _goal_np(self, feats: list[str], with_attr: bool | None = None) -> tuple[str, dict[str, str]]:
        """ELD names the goal: type, and the colour with p_attr_with_type (or as asked)."""
        if with_attr is None:
            with_attr = self.t.chance(self.cfg.p_attr_with_type)
        attr = self.attr if with_attr else None
        self.told_type = True
        self.told_attr = self.told_attr or with_attr
        return self.t.np(self.type, attr, feats, ELD), _slots(self.type, attr)

    def _one(self, feats: list[str]) -> str:
        self.told_attr = True
        return self.t.np(None, self.attr, feats, ELD, det="the")

    # -- the task --------------------------------------------------------------------------------

    def run(self) -> list[_Act]:
        self._opening()
        while not self.done:
            if len(self.acts) >= self.cfg.max_moves_per_task - 4:
                self._give_up()
                break
            self._hel_step()
            if not self.done:
                self._eld_step()
        return self.acts

    def _opening(self) -> None:
        t, cfg = self.t, self.cfg
        if t.chance(cfg.p_eld_ready):
            self._say(ELD, t.pick(ELD_READY), "ready")
        elif t.chance(0.2):
            self._say(HEL, t.pick(HEL_READY), "ready", action="acknowledge")
        w = np.asarray(cfg.opening_mix, dtype=float)
        pattern = ("type_only", "location_only", "both", "neither")[int(t.rng.choice(4, p=w / w.sum()))]
        self.opening = pattern
        feats: list[str] = []
        refs: dict[str, str] = {}
        point = None
        if pattern in ("type_only", "both"):
            np_text, refs = self._goal_np(feats)
            template, da = _phrase(t, ELD_OPEN_OBJECT)
            text = template.format(np=np_text)
        else:
            template, da = _phrase(t, ELD_OPEN_LOC_ONLY if pattern == "location_only" else ELD_OPEN_NEITHER)
            text = template
        if pattern in ("both", "location_only"):
            loc = self.location if self.knows else self._guess()
            self._tell_location(loc)
            refs["location"] = loc
            if pattern == "both" and t.chance(cfg.p_eld_point * 0.5):
                text, point = text + " " + t.pick(("from over there", "over there", "in there")), loc
                feats.append("deixis")
            elif pattern == "both":
                text = text + " " + t.pick(ELD_LOC_SUFFIX if self.knows else ELD_LOC_SUFFIX_GUESS)
            text = text.format(loc=t.loc(loc, feats), locn=t.locn(loc, feats))
        act = self._say(ELD, "{x}", da, refs, feats, point=point, x=text)
        self._hear(act.refs, point)

    # -- HEL -------------------------------------------------------------------------------------

    def _hel_step(self) -> None:
        h, t = self.h, self.t
        if h.obj is not None:
            return self._hand_over() if self.verdict == "yes" else self._put_back()
        if h.open_loc is not None:
            return self._look_inside()
        if h.type_hyp is None and (h.loc_hyp is None or t.chance(0.5)):
            return self._ask_object()
        if h.loc_hyp is None:
            if not self.dont_know and t.chance(self.cfg.p_hel_ask_location):
                return self._ask_location()
            unsearched = [loc for loc in self.inv.locations if loc not in h.searched] or list(self.inv.locations)
            return self._open(t.pick(unsearched))
        if not h.verified_loc and t.chance(self.cfg.p_verify_location):
            return self._verify_location()
        if h.type_hyp and not h.verified_type and t.chance(self.cfg.p_verify_type):
            return self._verify_type()
        if self.pending in ("request", "answer") and t.chance(self.cfg.p_hel_ack * 0.5):
            self._acknowledge()
        self._open(h.loc_hyp)

    def _acknowledge(self) -> None:
        feats: list[str] = []
        h = self.h
        template = self.t.pick(HEL_ACK)
        if "{np}" in template and h.type_hyp is None:
            template = "okay"
        refs = _slots(h.type_hyp, h.attr_hyp) if "{np}" in template else {}
        self._say(HEL, template, "acknowledge", refs, feats, action="acknowledge",
                  np=lambda: self.t.np(h.type_hyp, h.attr_hyp, feats, HEL))

    def _ask_object(self) -> None:
        template, da = _phrase(self.t, HEL_ASK_OBJECT)
        self._say(HEL, template, da, action="ask_object")
        self.pending = "ask_object"

    def _ask_attr(self) -> None:
        feats: list[str] = []
        template = self.t.pick(HEL_ASK_ATTR)
        refs = _slots(self.h.type_hyp) if "{type}" in template else {}
        self._say(HEL, template, "query-w", refs, feats, action="ask_object", type=self._word(self.h.type_hyp, feats))
        self.pending = "ask_attr"

    def _ask_location(self) -> None:
        feats: list[str] = []
        template = self.t.pick(HEL_ASK_LOC_AGAIN if self.h.searched else HEL_ASK_LOC)
        if "{type}" in template and self.h.type_hyp is None:
            template = "where is it?"
        refs = _slots(self.h.type_hyp) if "{type}" in template else {}
        self._say(HEL, template, "query-w", refs, feats, action="ask_location",
                  type=lambda: self.t.word(self.h.type_hyp, feats))
        self.pending = "ask_location"

    def _verify_type(self) -> None:
        feats: list[str] = []
        h = self.h
        template, da = _phrase(self.t, HEL_VERIFY_TYPE)
        self._say(HEL, template, da, _slots(h.type_hyp, h.attr_hyp), feats, action="verify_type",
                  np=lambda: self.t.np(h.type_hyp, h.attr_hyp, feats, HEL, det=self.t.pick(("the", "a"))))
        h.verified_type = True
        self.pending = "verify_type"

    def _verify_location(self) -> None:
        """verify_location: point at the place while checking ('in here?')."""
        feats: list[str] = []
        loc = self.h.loc_hyp
        template, da = _phrase(self.t, HEL_VERIFY_LOC)
        if not any(k in template for k in ("{loc}", "{locn}", "{locw}")):
            feats.append("deixis")
        self._say(HEL, template, da, _slots(loc=loc), feats, point=loc, action="verify_location",
                  loc=lambda: self.t.loc(loc, feats), locn=lambda: self.t.locn(loc, feats),
                  locw=self._word(loc, feats))
        self.h.verified_loc = True
        self.pending = "verify_location"

    def _open(self, loc: str) -> None:
        """search_location: open the believed (or a not yet searched) place, talking or not."""
        t = self.t
        if t.chance(0.45):
            feats: list[str] = []
            template, da = _phrase(t, HEL_OPEN_TALK)
            refs = _slots(loc=loc) if "{loc" in template else {}
            self._say(HEL, template, da, refs, feats, ho=("open", loc), action="search_location",
                      loc=lambda: t.loc(loc, feats), locn=lambda: t.locn(loc, feats))
        else:
            self._silent(HEL, "search_location", ho=("open", loc))
        self.h.open_loc = self.h.loc_hyp = loc
        self.pending = "opened"

    def _candidates(self) -> list[str]:
        h = self.h
        out = []
        for o in self.scene[h.open_loc]:
            attr, type_ = self.inv.split_object(o)  # type: ignore[misc]
            if o not in h.rejected and type_ == h.type_hyp and h.attr_hyp in (None, attr):
                out.append(o)
        return out

    def _look_inside(self) -> None:
        h, t = self.h, self.t
        if h.type_hyp is None:
            return self._ask_object()
        cands = self._candidates()
        if not cands:
            return self._not_here()
        if h.attr_hyp is None and len(cands) > 1 and not t.chance(self.cfg.p_hel_guess_colour):
            return self._ask_attr()
        self._show(t.pick(cands))

    def _show(self, obj: str) -> None:
        """verify_object: take the object out and show it ('this one?'), at most one H-O per utterance."""
        t, h = self.t, self.h
        attr, type_ = self.inv.split_object(obj)  # type: ignore[misc]
        feats: list[str] = []
        named = t.chance(0.3)
        template, da_options = t.pick(HEL_SHOW_NAMED if named else HEL_SHOW_PLAIN)
        if isinstance(da_options, str):
            da = da_options
        else:  # the same "this one?" is a check when HEL is confident about the object, a query-yn when not
            da = "check" if (h.attr_hyp is not None) == t.chance(0.8) else "query-yn"
        q_refs: dict[str, str] = {}
        if named:
            has_type = "{np}" in template or "{type}" in template
            has_attr = any(k in template for k in ("{np}", "{attr}", "{one}"))
            q_refs = _slots(type_ if has_type else None, attr if has_attr else None)
        fill = dict(np=lambda: t.np(type_, attr, feats, HEL), one=lambda: t.np(None, attr, feats, HEL),
                    type=self._word(type_, feats), attr=attr)
        style = int(t.rng.choice(4, p=[0.45, 0.25, 0.15, 0.15]))
        if style == 0:     # take out silently, then show with the question
            self._silent(HEL, "verify_object", ho=("take-out", obj))
            self._say(HEL, template, da, q_refs, feats, ho=("show", obj), action="verify_object", **fill)
        elif style == 1:   # ask while taking it out
            self._say(HEL, template, da, q_refs, feats, ho=("take-out", obj), action="verify_object", **fill)
        elif style == 2:   # comment while taking it out, then show and ask
            c_feats: list[str] = []
            c_template, c_da = _phrase(t, HEL_TAKEOUT_TALK)
            c_refs = _slots(type_) if "{a_np}" in c_template else {}
            self._say(HEL, c_template, c_da, c_refs, c_feats, ho=("take-out", obj), action="verify_object",
                      a_np=lambda: t.np(type_, None, c_feats, HEL, det="a"))
            self._say(HEL, template, da, q_refs, feats, ho=("show", obj), action="verify_object", **fill)
        else:              # take it out and hold it up without a word
            self._silent(HEL, "verify_object", ho=("take-out", obj))
            self._silent(HEL, "verify_object", ho=("show", obj))
        h.obj = obj
        self.verdict = None
        self.pending = "showing"

    def _not_here(self) -> None:
        t, h = self.t, self.h
        loc = h.open_loc
        feats: list[str] = []
        template, da = _phrase(t, HEL_NOT_HERE)
        refs = _slots(h.type_hyp if "{type}" in template else None, loc=loc if "{loc}" in template else None)
        fill = dict(type=self._word(h.type_hyp, feats), loc=lambda: t.loc(loc, feats))
        after_put_back = bool(self.acts) and self.acts[-1].ho is not None and self.acts[-1].ho[0] == "put-back"
        if t.chance(0.4) and not after_put_back:   # (a close right after a put-back would belong to it)
            self._say(HEL, template, da, refs, feats, ho=("close", loc), action="acknowledge", **fill)
        else:
            self._say(HEL, template, da, refs, feats, action="acknowledge", **fill)
            if t.chance(0.7):
                self._close(loc)
        h.searched.append(loc)
        h.open_loc = h.loc_hyp = None
        self.pending = "not_here"

    def _put_back(self) -> None:
        """put_back after ELD said no; a close right after it belongs to the put-back."""
        t, h = self.t, self.h
        obj = h.obj
        if t.chance(0.4):
            template, da = _phrase(t, HEL_PUTBACK)
            self._say(HEL, template, da, ho=("put-back", obj), action="put_back")
        else:
            self._silent(HEL, "put_back", ho=("put-back", obj))
        h.rejected.append(obj)
        h.obj = None
        if h.type_hyp is not None and not self._candidates() and t.chance(0.3):
            self._close(h.open_loc)
            h.searched.append(h.open_loc)
            h.open_loc = h.loc_hyp = None
        self.pending = "put_back"

    def _hand_over(self) -> None:
        t, h = self.t, self.h
        feats: list[str] = []
        template, da = _phrase(t, HEL_HANDOVER)
        type_ = self.inv.split_object(h.obj)[1]  # type: ignore[index]
        refs = _slots(type_) if "{type}" in template else {}
        self._say(HEL, template, da, refs, feats, ho=("hand-over", h.obj), action="hand_over",
                  type=self._word(type_, feats))
        self.success = h.obj == self.target
        h.obj = None
        if t.chance(0.85):
            self._say(ELD, t.pick(ELD_THANKS), "acknowledge")
            if t.chance(0.4):
                self._say(HEL, t.pick(HEL_WELCOME), "acknowledge", action="acknowledge")
        if h.open_loc is not None and t.chance(0.5):
            self._close(h.open_loc)
        self.done = True

    def _give_up(self) -> None:
        """ELD gives up ('never mind'); HEL tidies up; the target is not handed over."""
        t, h = self.t, self.h
        template, da = _phrase(t, ELD_GIVE_UP)
        self._say(ELD, template, da)
        self._say(HEL, t.pick(HEL_SORRY), "acknowledge", action="acknowledge")
        if h.obj is not None:
            self._silent(HEL, "put_back", ho=("put-back", h.obj))
            h.obj = None
        if h.open_loc is not None and t.chance(0.7):
            self._close(h.open_loc)
        self.done = True

    # -- ELD -------------------------------------------------------------------------------------

    def _eld_step(self) -> None:
        handler = {
            "ask_object": self._answer_object, "ask_attr": self._answer_attr,
            "ask_location": self._answer_location, "verify_type": self._answer_verify_type,
            "verify_location": self._answer_verify_location, "opened": self._react_opened,
            "not_here": self._react_not_here, "showing": self._react_shown,
        }.get(self.pending, self._react_quiet)
        handler()

    def _answer(self, text: str, da: str, refs: dict[str, str], feats: list[str], point: str | None = None) -> None:
        act = self._say(ELD, "{x}", da, refs, feats, point=point, x=text)
        self._hear(act.refs, point)
        self.pending = "answer"

    def _point_at_goal(self, da: str) -> None:
        """Deixis: 'that one' while pointing at the goal object."""
        self.told_type = self.told_attr = True
        self._answer(self.t.pick(ELD_DEICTIC_OBJ), da, _slots(self.type, self.attr), ["deixis"],
                     point=self.target)

    def _answer_object(self) -> None:
        t = self.t
        if self._visible_goal() and t.chance(self.cfg.p_eld_point):
            return self._point_at_goal("reply-w")
        feats: list[str] = []
        np_text, refs = self._goal_np(feats)
        text = t.pick(ELD_GIVE_OBJECT).format(np=np_text)
        if self.h.loc_hyp is None and self.h.open_loc is None and t.chance(0.2):
            loc = self.location if self.knows else self._guess()
            self._tell_location(loc)
            refs["location"] = loc
            text += " " + t.pick(ELD_LOC_SUFFIX if self.knows else ELD_LOC_SUFFIX_GUESS).format(
                loc=t.loc(loc, feats), locn=t.locn(loc, feats))
        self._answer(text, "reply-w", refs, feats)

    def _answer_attr(self) -> None:
        t = self.t
        if self._visible_goal() and t.chance(self.cfg.p_eld_point):
            return self._point_at_goal("reply-w")
        feats: list[str] = []
        text = t.pick(ELD_GIVE_ATTR).format(one=self._one(feats), attr=self.attr)
        self._answer(text, "reply-w", _slots(None, self.attr), feats)

    def _answer_location(self) -> None:
        t = self.t
        if not self.knows and self.stated_loc is None and not self.dont_know and t.chance(self.cfg.p_dont_know):
            template, da = _phrase(t, ELD_DONT_KNOW)
            self._say(ELD, template, da)
            self.dont_know = True
            self.pending = "answer"
            return
        loc = self.location if self.knows else self._guess()
        self._tell_location(loc)
        feats: list[str] = []
        if self.knows and t.chance(self.cfg.p_eld_ho):
            act = self._say(ELD, t.pick(ELD_OPEN_SELF), "explain", _slots(loc=loc), ["deixis"], ho=("open", loc))
            self._hear(act.refs)
            self.h.open_loc = self.h.loc_hyp = loc
            self.pending = "answer"
            return
        if t.chance(self.cfg.p_eld_point):
            self._answer(t.pick(ELD_DEICTIC_LOC), "reply-w", _slots(loc=loc), ["deixis"], point=loc)
            if t.chance(0.15):   # making sure HEL follows the gesture
                self._say(ELD, t.pick(ELD_ALIGN), "align")
            return
        text = t.pick(ELD_GIVE_LOC if self.knows else ELD_GIVE_LOC_GUESS).format(
            loc=t.loc(loc, feats), locn=t.locn(loc, feats))
        self._answer(text, "reply-w", _slots(loc=loc), feats, point=loc if t.chance(0.15) else None)

    def _correct(self, x_text: str, refs: dict[str, str], feats: list[str]) -> None:
        """ELD rejects and corrects: 'no, the red one' in one go, or 'no' then a clarification."""
        t = self.t
        if t.chance(0.4):
            self._say(ELD, t.pick(ELD_NO), "reply-n")
            act = self._say(ELD, "{x}", "clarify", refs, feats, x=x_text)
        else:
            act = self._say(ELD, t.pick(ELD_NO_CORRECT), "reply-n", refs, feats, x=x_text)
        self._hear(act.refs)

    def _answer_verify_type(self) -> None:
        t, h = self.t, self.h
        if h.type_hyp == self.type and h.attr_hyp in (None, self.attr):
            self._say(ELD, t.pick(ELD_YES), "reply-y")
        else:
            self.misunderstanding = True
            feats: list[str] = []
            np_text, refs = self._goal_np(feats, with_attr=h.attr_hyp is not None or t.chance(0.5))
            h.type_hyp = h.attr_hyp = None
            self._correct(np_text, refs, feats)
        self.pending = "answer"

    def _answer_verify_location(self) -> None:
        t, h = self.t, self.h
        if self.belief is None:
            self.belief = self._guess()
        if h.loc_hyp == self.belief:
            self._tell_location(self.belief)
            self._say(ELD, t.pick(ELD_YES_LOC), "reply-y")
        else:
            self.misunderstanding = self.misunderstanding or self.stated_loc is not None
            self._tell_location(self.belief)
            h.loc_hyp = None
            if t.chance(0.3):
                self._say(ELD, t.pick(ELD_NO_LOC), "reply-n")
            else:
                feats: list[str] = []
                self._correct(t.loc(self.belief, feats), _slots(loc=self.belief), feats)
        self.pending = "answer"

    def _react_opened(self) -> None:
        t, h = self.t, self.h
        opened = h.open_loc
        if self.stated_loc is not None and opened != self.stated_loc:
            self._reject_opened(opened)
        elif self.stated_loc is None and self.knows and opened != self.location and t.chance(0.7):
            self._tell(ELD_TELL_LOC, self.location)
        elif self._visible_goal() and t.chance(self.cfg.p_eld_point):
            if t.chance(0.2):   # a silent pointing gesture is a move of its own
                self._silent(ELD, point=self.target)
                self._hear({}, self.target)
                self.told_type = self.told_attr = True
                self.pending = "answer"
            else:
                self._point_at_goal(t.pick(("instruct", "clarify")))
        elif t.chance(self.cfg.p_eld_query):
            self._eld_query()
        elif self.told_type and not self.told_attr and t.chance(0.3):
            feats: list[str] = []
            self._answer(t.pick(ELD_CLARIFY_ATTR).format(one=self._one(feats), attr=self.attr), "clarify",
                         _slots(None, self.attr), feats)
        else:
            if t.chance(0.25):
                self._say(ELD, t.pick(ELD_ACK), "acknowledge")
            self.pending = "quiet"

    def _reject_opened(self, opened: str) -> None:
        """HEL opened another place than ELD said: 'no, not there' + the place; HEL closes it again."""
        t, h = self.t, self.h
        self.misunderstanding = True
        self._say(ELD, t.pick(ELD_NO_LOC), "reply-n")
        self._tell(ELD_TELL_LOC, self.stated_loc, clarify=True)
        self._close(opened)
        h.open_loc = None
        if h.loc_hyp == opened:
            h.loc_hyp = None

    def _tell(self, bank: Sequence[Phrase], loc: str, clarify: bool = False, point: str | None = None) -> None:
        t = self.t
        feats: list[str] = ["deixis"] if point else []
        template, da = _phrase(t, bank)
        if clarify and da == "explain" and t.chance(0.5):
            da = "clarify"
        self._tell_location(loc)
        act = self._say(ELD, template, da, _slots(loc=loc), feats, point=point, loc=lambda: t.loc(loc, feats),
                        locn=lambda: t.locn(loc, feats))
        self._hear(act.refs, point)
        self.pending = "answer"

    def _eld_query(self) -> None:
        """ELD asks while HEL searches; HEL answers without acting."""
        t, h = self.t, self.h
        if t.chance(0.7):
            self._say(ELD, t.pick(ELD_QUERY_YN), "query-yn")
            found = h.type_hyp is not None and bool(self._candidates())
            self._say(HEL, t.pick(HEL_YES if found else HEL_NOT_YET), "reply-y" if found else "reply-n",
                      action="acknowledge")
        else:
            self._say(ELD, t.pick(ELD_QUERY_W), "query-w")
            inside = self.scene[h.open_loc]
            if not inside:
                self._say(HEL, t.pick(("nothing", "it's empty", "nothing at all")), "reply-w", action="acknowledge")
            else:
                attr, type_ = self.inv.split_object(t.pick(inside))  # type: ignore[misc]
                feats: list[str] = []
                self._say(HEL, t.pick(HEL_DESCRIBE), "reply-w", _slots(type_, attr), feats,
                          action="acknowledge", a_np=lambda: t.np(type_, attr, feats, HEL, det="a"))
        self.pending = "quiet"

    def _react_not_here(self) -> None:
        t = self.t
        loc = self.h.searched[-1]
        if loc == self.location:     # it is there: HEL got the object wrong
            self.misunderstanding = True
            feats: list[str] = []
            np_text, refs = self._goal_np(feats, with_attr=True)
            point = loc if t.chance(self.cfg.p_eld_point) else None
            if point:
                feats.append("deixis")
            template = t.pick(("but it's there, {np}", "it is in there, {np}", "it should be there, {np}",
                               "look again, {np}", "it's there, {np}"))
            act = self._say(ELD, template, t.pick(("explain", "clarify")), {**refs, "location": loc}, feats,
                            point=point, np=np_text)
            self._hear(act.refs, point)
            if self.h.loc_hyp != loc:   # "there" is the place HEL just searched: understood, not annotated
                self.h.loc_hyp, self.h.verified_loc = loc, False
            self.pending = "answer"
            return
        if loc not in self.excluded:
            self.excluded.append(loc)
        if self.stated_loc == loc:
            self.wrong_guesses += 1
            if t.chance(self.cfg.p_give_up):
                return self._give_up()
        if self.knows:
            return self._tell(ELD_TELL_LOC, self.location)
        if t.chance(0.2):   # not an answer to a question here, so an explain
            self._say(ELD, t.pick(ELD_DONT_KNOW)[0], "explain")
            self.stated_loc = self.belief = None
            self.dont_know = True
            self.pending = "answer"
            return
        new = self._guess()
        self._tell(ELD_REGUESS, new, point=new if t.chance(self.cfg.p_eld_point * 0.5) else None)

    def _react_shown(self) -> None:
        t, h = self.t, self.h
        if h.obj == self.target:
            self.verdict = "yes"
            self.pending = "answer"
            if not t.chance(0.07):
                self._say(ELD, t.pick(ELD_YES), "reply-y")
                return
            feats: list[str] = []   # ELD double-checks before accepting
            template = t.pick(ELD_CHECK)
            refs = _slots(self.type if "{np}" in template else None, self.attr)
            self._say(ELD, template, "check", refs, feats, np=lambda: t.np(self.type, self.attr, feats, ELD, "the"),
                      one=lambda: t.np(None, self.attr, feats, ELD, "the"), attr=self.attr)
            self._say(HEL, t.pick(HEL_YES), "reply-y", action="acknowledge")
            self._say(ELD, t.pick(ELD_YES[:10]), t.pick(("reply-y", "acknowledge")))
            return
        self.misunderstanding = True
        self.verdict = "no"
        if t.chance(self.cfg.p_give_up_repair):
            return self._give_up()
        shown_type = self.inv.split_object(h.obj)[1]  # type: ignore[index]
        feats = []
        self.pending = "answer"
        if self._visible_goal() and t.chance(self.cfg.p_eld_point):
            self._say(ELD, t.pick(ELD_NO), "reply-n")
            if t.chance(0.3):
                self._say(ELD, t.pick(ELD_CLARIFY_OTHER), "clarify", {}, ["deixis"], point=self.target)
                self._hear({}, self.target)
            else:
                self._point_at_goal("clarify")
        elif shown_type != self.type:
            np_text, refs = self._goal_np(feats, with_attr=t.chance(0.5))
            h.type_hyp = h.attr_hyp = None
            self._correct(np_text, refs, feats)
        elif t.chance(0.2):
            self._say(ELD, t.pick(ELD_NO), "reply-n")
            h.attr_hyp = None
        else:
            self._correct(self._one(feats), _slots(None, self.attr), feats)

    def _react_quiet(self) -> None:
        """After an acknowledgement, a put-back or an answer: mostly silence, sometimes more detail."""
        t = self.t
        self.pending = "quiet"
        if not self.told_type and self.h.type_hyp is None and t.chance(0.3):
            feats: list[str] = []
            np_text, refs = self._goal_np(feats)
            return self._answer(np_text, "clarify", refs, feats)
        if self.told_type and not self.told_attr and t.chance(0.2):
            feats = []
            return self._answer(t.pick(ELD_CLARIFY_ATTR).format(one=self._one(feats), attr=self.attr), "clarify",
                                _slots(None, self.attr), feats)
        if t.chance(0.08):
            self._say(ELD, t.pick(ELD_ALIGN), "align")
            self._say(HEL, t.pick(HEL_YES), "reply-y", action="acknowledge")


# ----------------------------------------------------------------------------- scenes, timing, sessions


def _scene(rng: np.random.Generator, cfg: SynthConfig, inv: Inventory) -> dict[str, list[str]]:
    """Objects per location; a few 'focus' types get several colours, so wrong-colour distractors exist."""
    objects = inv.objects
    lo, hi = cfg.objects_per_location
    counts = [int(rng.integers(lo, hi + 1)) for _ in inv.locations]
    total = min(sum(counts), len(objects))
    focus = set(rng.choice(len(inv.types), size=min(3, len(inv.types)), replace=False).tolist())
    w = np.array([3.0 if inv.types.index(inv.split_object(o)[1]) in focus else 1.0 for o in objects])
    chosen = rng.choice(len(objects), size=total, replace=False, p=w / w.sum()).tolist()
    scene: dict[str, list[str]] = {}
    pos = 0
    for loc, n in zip(inv.locations, counts):
        scene[loc] = [objects[i] for i in chosen[pos:pos + n]]
        pos += n
    return scene


def _targets(rng: np.random.Generator, scene: Mapping[str, list[str]], inv: Inventory, n: int) -> list[str]:
    """Task targets, preferring objects with a same-type distractor somewhere in the scene."""
    placed = [o for loc in inv.locations for o in scene[loc]]
    types = Counter(inv.split_object(o)[1] for o in placed)
    w = np.array([3.0 if types[inv.split_object(o)[1]] > 1 else 1.0 for o in placed])
    n = min(n, len(placed))
    return [placed[i] for i in rng.choice(len(placed), size=n, replace=False, p=w / w.sum()).tolist()]


def _ms(seconds: float) -> int:
    return int(round(seconds * 1000))


class _Clock:
    """Lays moves out in time: speech from word count, pauses, gestures overlapping speech, long H-O actions."""

    def __init__(self, rng: np.random.Generator, cfg: SynthConfig, t0_ms: int) -> None:
        self.rng, self.cfg = rng, cfg
        self.cursor = t0_ms
        self.last_start = t0_ms - 1000
        self.last_end = {ELD: 0, HEL: 0}
        self.prev_speaker: str | None = None
        self.prev_tail = False

    def _u(self, lo: float, hi: float) -> float:
        return lo + (hi - lo) * float(self.rng.random())

    def _overlapping(self, utt_ms: int, dur_range: tuple[float, float]) -> tuple[int, int]:
        """A gesture span (relative to the utterance start) that overlaps the utterance."""
        dur = _ms(self._u(*dur_range))
        start = _ms(self._u(-0.3, 0.5 * utt_ms / 1000))
        start = min(start, utt_ms - 50)
        return start, max(start + dur, 100)

    def place(self, act: _Act) -> Move:
        cfg = self.cfg
        comps: dict[str, tuple[int, int]] = {}
        if act.text:
            words = len(act.text.split())
            dur = max(0.3, words / cfg.words_per_second * float(self.rng.lognormal(0.0, 0.2)))
            comps["utt"] = (0, _ms(dur))
        for kind, present, dur_range in (("point", act.point, cfg.point_duration_s),
                                         ("ho", act.ho, cfg.ho_duration_s)):
            if present is None:
                continue
            if "utt" in comps:
                comps[kind] = self._overlapping(comps["utt"][1], dur_range)
            else:
                comps[kind] = (0, _ms(self._u(*dur_range)))
        shift = -min(s for s, _ in comps.values())
        span = max(e for _, e in comps.values()) + shift
        lo, hi = cfg.pause_s
        begin = self.cursor + _ms(lo + (hi - lo) * float(self.rng.beta(1.3, 3.0)))
        if act.speaker != self.prev_speaker and self.prev_tail and self.rng.random() < 0.3:
            begin = self.cursor - _ms(self._u(0.1, 0.6))   # ELD speaks while HEL is still handling
        begin = max(begin, self.last_end[act.speaker] + 150, self.last_start + 150)
        spans = {k: (begin + s + shift, begin + e + shift) for k, (s, e) in comps.items()}
        end = begin + span
        self.prev_tail = "utt" not in spans or end > spans["utt"][1]
        self.prev_speaker, self.last_start = act.speaker, begin
        self.last_end[act.speaker] = end
        self.cursor = max(self.cursor, end)
        return Move(speaker=act.speaker, start_ms=begin, end_ms=end, text=act.text, da=act.da, da_clean=act.da,
                    refs=act.refs, point=act.point, ho_action=act.ho[0] if act.ho else None,
                    ho_target=act.ho[1] if act.ho else None, utt_span=spans.get("utt"),
                    point_span=spans.get("point"), ho_span=spans.get("ho"), hel_action=act.hel_action,
                    features=act.features)


def _annotation_noise(rng: np.random.Generator, move: Move, rate: float, tags: Sequence[str]) -> Move:
    """With `rate`, the annotated label becomes a plausible neighbour of the intended one."""
    if move.da is None or rng.random() >= rate:
        return move
    options = [d for d in DA_NEIGHBOURS.get(move.da, ()) if d in tags]
    if not options:
        return move
    return replace(move, da=options[int(rng.integers(len(options)))])


def _session_date(seed: int, index: int, rng: np.random.Generator) -> str:
    base = datetime(2014, 3, 3, 9, 0, 0, tzinfo=timezone(timedelta(hours=1)))
    day = (seed % 97) + index // 3
    return (base + timedelta(days=day, minutes=int(rng.integers(0, 8 * 60)),
                             seconds=int(rng.integers(0, 60)))).isoformat()


def check_inventory(inv: Inventory) -> None:
    """The generator speaks HCRC Map Task acts and the six H-O actions; refuse an inventory lacking them."""
    needed = {d for tags in DA_NEIGHBOURS.values() for d in tags} | set(DA_NEIGHBOURS)
    missing = sorted(needed - set(inv.da_tags)) + sorted(
        {"open", "close", "take-out", "show", "hand-over", "put-back"} - set(inv.ho_actions))
    if missing:
        raise ValueError(f"inventory lacks tags the generator uses: {missing}")
    if min(len(inv.types), len(inv.attributes), len(inv.locations)) < 2:
        raise ValueError("inventory needs at least 2 types, 2 attributes and 2 locations")


def _generate_session(index: int, seq: np.random.SeedSequence, cfg: SynthConfig, inv: Inventory,
                      seed: int) -> Session:
    rng_dialogue, rng_time, rng_noise = (np.random.default_rng(s) for s in seq.spawn(3))
    talk = _Talk(rng_dialogue, cfg, inv)
    scene = _scene(rng_dialogue, cfg, inv)
    n_tasks = int(rng_dialogue.integers(cfg.tasks_per_session[0], cfg.tasks_per_session[1] + 1))
    targets = _targets(rng_dialogue, scene, inv, n_tasks)
    clock = _Clock(rng_time, cfg, _ms(float(rng_time.uniform(1.0, 5.0))))
    date = _session_date(seed, index, rng_time)
    initial = {loc: tuple(objs) for loc, objs in scene.items()}
    tasks: list[Task] = []
    for task_id, target in enumerate(targets):
        location = next(loc for loc in inv.locations if target in scene[loc])
        sim = _TaskSim(talk, inv, scene, target, location)
        acts = sim.run()
        moves = [_annotation_noise(rng_noise, clock.place(a), cfg.da_noise, inv.da_tags) for a in acts]
        start = moves[0].start_ms - _ms(float(rng_time.uniform(0.1, 0.5)))
        end = clock.cursor + _ms(float(rng_time.uniform(0.1, 0.5)))
        tasks.append(Task(task_id=task_id, target_object=target, target_type=sim.type, target_attribute=sim.attr,
                          target_location=location, start_ms=start, end_ms=end, success=sim.success,
                          moves=tuple(moves), eld_knows_location=sim.knows, opening=sim.opening,
                          misunderstanding=sim.misunderstanding, wrong_guesses=sim.wrong_guesses))
        if sim.success:
            scene[location].remove(target)
        clock.cursor = end + _ms(clock._u(*cfg.task_gap_s))
    return Session(session_id=f"session_{index:03d}", seed=seed, date=date, scene=initial, tasks=tuple(tasks))


def generate_corpus(cfg: SynthConfig, inventory: Inventory, seed: int, progress: bool = False) -> list[Session]:
    """The ground truth of a synthetic corpus: `cfg.n_sessions` sessions, deterministic in `seed`.

    Session i depends only on (seed, i, cfg, inventory), so a bigger corpus
    extends a smaller one with the same seed.
    """
    check_inventory(inventory)
    children = np.random.SeedSequence(seed).spawn(cfg.n_sessions)
    return [_generate_session(i, seq, cfg, inventory, seed)
            for i, seq in enumerate(tqdm(children, desc="synth", unit="session", disable=not progress))]


# ----------------------------------------------------------------------------- EAF layout and report

#: Linguistic type of each tier kind (utterances, gestures, actions and tasks are time-aligned;
#: dialogue acts and referents are 1-1 symbolic associations of an utterance).
LINGUISTIC_TYPES: dict[str, LinguisticType] = {
    "utt": LinguisticType("utterance"),
    "da": LinguisticType("dialogue-act", time_alignable=False, constraint="Symbolic_Association"),
    "ref": LinguisticType("referents", time_alignable=False, constraint="Symbolic_Association"),
    "point": LinguisticType("pointing"),
    "ho": LinguisticType("haptic-ostensive"),
    "task": LinguisticType("task"),
}
AUTHOR = "corpus-tools synth (synthetic corpus)"


def session_document(session: Session, tiers: TierNames | None = None) -> EafDocument:
    """The EAF layout of one session: per speaker utt (+ da, ref children), point, ho; then task."""
    tiers = tiers or TierNames()
    out: list[Tier] = []
    for speaker in (ELD, HEL):
        moves = [m for m in session.moves if m.speaker == speaker]
        utts = [m for m in moves if m.text]
        utt_tier = tiers.name("utt", speaker)
        lt = LINGUISTIC_TYPES
        out += [
            Tier(utt_tier, lt["utt"].type_id, tuple(AlignedAnnotation(*m.utt_span, m.text) for m in utts),
                 participant=speaker),
            Tier(tiers.name("da", speaker), lt["da"].type_id,
                 tuple(RefAnnotation(i, m.da) for i, m in enumerate(utts)), parent=utt_tier, participant=speaker),
            Tier(tiers.name("ref", speaker), lt["ref"].type_id,
                 tuple(RefAnnotation(i, m.ref_value) for i, m in enumerate(utts) if m.ref_value),
                 parent=utt_tier, participant=speaker),
            Tier(tiers.name("point", speaker), lt["point"].type_id,
                 tuple(AlignedAnnotation(*m.point_span, m.point) for m in moves if m.point), participant=speaker),
            Tier(tiers.name("ho", speaker), lt["ho"].type_id,
                 tuple(AlignedAnnotation(*m.ho_span, m.ho_value) for m in moves if m.ho_action),
                 participant=speaker),
        ]
    out.append(Tier(tiers.name("task"), LINGUISTIC_TYPES["task"].type_id,
                    tuple(AlignedAnnotation(t.start_ms, t.end_ms, t.value) for t in session.tasks)))
    urn_rng = np.random.default_rng([session.seed, int(session.session_id.rsplit("_", 1)[-1])])
    urn = "urn:nl-mpi-tools-elan-eaf:" + str(uuid.UUID(bytes=urn_rng.bytes(16), version=4))
    return EafDocument(author=AUTHOR, date=session.date, tiers=tuple(out),
                       linguistic_types=tuple(LINGUISTIC_TYPES.values()), urn=urn)


def _opening_of(task: Task) -> str:
    """Measured opening pattern: the referents of ELD's first utterance that is not a 'ready'."""
    first = next((m for m in task.moves if m.speaker == ELD and m.text and m.da_clean != "ready"), None)
    refs = first.refs if first else {}
    has_type, has_loc = "type" in refs, "location" in refs
    return {(True, False): "type_only", (False, True): "location_only", (True, True): "both",
            (False, False): "neither"}[(has_type, has_loc)]


def phenomena(sessions: Sequence[Session], inventory: Inventory | None = None) -> dict[str, int]:
    """How often each modelled phenomenon occurs (tasks, features of utterances, gestures, actions)."""
    inv = inventory or Inventory()
    c: Counter[str] = Counter()
    labels: dict[str, set[str]] = {}
    for s in sessions:
        for t in s.tasks:
            c["task_misunderstanding"] += t.misunderstanding
            c["task_unsuccessful"] += not t.success
            c["task_wrong_guess"] += t.wrong_guesses > 0
            c["task_eld_knows_location" if t.eld_knows_location else "task_eld_guesses_location"] += 1
            c[f"opening_{_opening_of(t)}"] += 1
            for m in t.moves:
                c.update(m.features)
                if m.point:
                    c[f"{m.speaker}_point_{'object' if inv.split_object(m.point) else 'location'}"] += 1
                if m.ho_action:
                    c[f"{m.speaker}_ho_{m.ho_action}"] += 1
                if m.text is None:
                    c["speechless_move"] += 1
                if m.hel_action is not None:
                    c[f"hel_{ACTION_NAMES[m.hel_action]}"] += 1
                if m.da:
                    c["annotation_noise"] += m.da != m.da_clean
                    labels.setdefault(m.text.lower(), set()).add(m.da_clean)
    c["context_dependent_texts"] = sum(len(v) > 1 for v in labels.values())
    return dict(sorted(c.items()))


def corpus_report(sessions: Sequence[Session], tiers: TierNames | None = None,
                  inventory: Inventory | None = None) -> dict[str, Any]:
    """The statistics docs/ARCHITECTURE.md calibrates the synthetic corpus against (all measured on the output)."""
    tiers = tiers or TierNames()
    tasks = [t for s in sessions for t in s.tasks]
    moves = [m for t in tasks for m in t.moves]
    utts = [m for m in moves if m.da]
    per_task = np.array([len(t.moves) for t in tasks], dtype=float)
    das = Counter(m.da for m in utts)
    openings = Counter(_opening_of(t) for t in tasks)
    n_tasks, n_utts = len(tasks), len(utts)
    tier_counts: Counter[str] = Counter()
    for s in sessions:
        for tier in session_document(s, tiers).tiers:
            tier_counts[tier.tier_id] += len(tier.annotations)
    lacking_type = [t for t in tasks if _opening_of(t) in ("location_only", "neither")]
    asked_type = [t for t in lacking_type if any(m.hel_action == ACTION_ID["ask_object"] for m in t.moves)]
    r = lambda x: round(float(x), 4)  # noqa: E731
    return {
        "corpus": "synthetic",
        "n_sessions": len(sessions),
        "n_tasks": n_tasks,
        "n_moves": len(moves),
        "n_utterances": n_utts,
        "moves_per_task": {"mean": r(per_task.mean()), "p50": r(np.percentile(per_task, 50)),
                           "p90": r(np.percentile(per_task, 90)), "max": int(per_task.max())},
        "misunderstanding_share": r(np.mean([t.misunderstanding for t in tasks])),
        "unsuccessful_share": r(1 - np.mean([t.success for t in tasks])),
        "wrong_guess_share": r(np.mean([t.wrong_guesses > 0 for t in tasks])),
        "eld_knows_location_share": r(np.mean([t.eld_knows_location for t in tasks])),
        "opening_shares": {k: r(openings[k] / n_tasks) for k in ("type_only", "location_only", "both", "neither")},
        "hel_asks_object_when_type_missing": r(len(asked_type) / len(lacking_type)) if lacking_type else None,
        "da_distribution": {k: r(das[k] / n_utts) for k in sorted(das)},
        "da_max_share": r(max(das.values()) / n_utts),
        "annotation_noise_share": r(np.mean([m.da != m.da_clean for m in utts])),
        "tiers": dict(sorted(tier_counts.items())),
        "phenomena": phenomena(sessions, inventory),
    }


# ----------------------------------------------------------------------------- output and CLI


def _install(payload: Mapping[str, bytes], out_dir: Path) -> None:
    """Publish the rendered files as the folder `out_dir` with `tables.staged_dir` (one rename, never
    a half-written corpus); an existing `out_dir` must be empty or an earlier synth output."""
    with staged_dir(out_dir, "synth") as tmp:
        for name, data in payload.items():
            (tmp / name).write_bytes(data)


FORMATS = ("eaf", "anvil")


def write_corpus(sessions: Sequence[Session], out_dir: str | Path, corpus: CorpusConfig | None = None,
                 extra_report: Mapping[str, Any] | None = None, fmt: str = "eaf",
                 anvil: AnvilMapping | None = None) -> dict[str, Any]:
    """Render every session to .eaf (or .anvil with `anvil`'s tracks), add synth_report.json,
    install into `out_dir`; returns the report."""
    corpus = corpus or CorpusConfig()
    report = {**dict(extra_report or {}), **corpus_report(sessions, corpus.tiers, corpus.inventory)}
    if fmt == "anvil":
        mapping = anvil or AnvilMapping()
        try:
            payload = {f"{s.session_id}.anvil": render_anvil(session_document(s, corpus.tiers), corpus.tiers,
                                                             mapping) for s in sessions}
        except ValueError as exc:
            raise InputError("anvil config", str(exc)) from None
    else:
        payload = {f"{s.session_id}.eaf": render_eaf(session_document(s, corpus.tiers)) for s in sessions}
    payload["synth_report.json"] = (json.dumps(report, indent=2, sort_keys=True) + "\n").encode("utf-8")
    _install(payload, Path(out_dir))
    return report


def resolve_config(preset: str | None, config_path: str | Path | None,
                   sessions: int | None) -> tuple[SynthConfig, CorpusConfig]:
    """Preset (default `paper`), then the config file's `synth:` section, then --sessions."""
    cfg = PRESETS[preset or "paper"]
    corpus = load_corpus_config(config_path)
    if config_path is not None:
        section = load_yaml(config_path).get("synth") or {}
        if not isinstance(section, dict):
            raise InputError(config_path, "synth: must be a mapping")
        cfg = synth_config_from_dict(section, cfg, str(config_path))
    if sessions is not None:
        if sessions < 1:
            raise InputError("--sessions", f"must be >= 1, got {sessions}")
        cfg = replace(cfg, n_sessions=sessions)
    try:
        check_inventory(corpus.inventory)
    except ValueError as exc:
        raise InputError(config_path or "<default config>", str(exc)) from None
    return cfg, corpus


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, help="output folder for session_NNN.eaf (.anvil) files")
    parser.add_argument("--format", choices=FORMATS, default="eaf",
                        help="annotation format: ELAN .eaf (default) or Anvil .anvil with the tracks of the "
                             "config's anvil: section")
    parser.add_argument("--preset", choices=sorted(PRESETS), default=None,
                        help="parameter set (default: paper); --sessions/--seed/--config override it")
    parser.add_argument("--sessions", type=int, default=None, help="number of sessions")
    parser.add_argument("--seed", type=int, default=None, help=f"random seed (default {DEFAULT_SEED})")
    parser.add_argument("--config", type=Path, default=None,
                        help="YAML with inventory:/tiers: sections and an optional synth: section (SynthConfig)")


def run(args: argparse.Namespace) -> int:
    cfg, corpus = resolve_config(args.preset, args.config, args.sessions)
    seed = DEFAULT_SEED if args.seed is None else args.seed
    t0 = time.perf_counter()
    sessions = generate_corpus(cfg, corpus.inventory, seed, progress=True)
    config_dump = {k: list(v) if isinstance(v, tuple) else v for k, v in vars(cfg).items()}
    report = write_corpus(sessions, args.out, corpus, {
        "generator": f"corpus-tools {__version__} synth", "preset": args.preset or "paper", "seed": seed,
        "synth_config": config_dump}, fmt=args.format, anvil=load_anvil_mapping(args.config))
    log.info("synth: wrote %d sessions, %d tasks, %d DA-labelled utterances (synthetic) to %s in %.1f s",
             report["n_sessions"], report["n_tasks"], report["n_utterances"], args.out, time.perf_counter() - t0)
    return 0
