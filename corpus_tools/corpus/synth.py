"""Generate a synthetic Find-task corpus (ELD asks HEL for an object) as ELAN .eaf files.

The real corpus is not public, so this stage writes annotation files in the
project's raw convention (tiers `{speaker}-utt/-da/-ref/-point/-ho` and
`task`) from a seeded generative model of the interaction. It is a model of
people, not of templates: ELD may know where the object is or only guess
(wrong guesses get corrected after HEL looks), either side may take the
initiative, HEL mishears or guesses a colour and gets corrected (after a
failed search for a misheard word it asks to confirm a confusable one), words vary
(synonyms, fillers, false starts, repairs, ellipsis, deixis with pointing),
and the same words carry different dialogue acts in different contexts, with
a configurable rate of annotation noise. The wording is realised from a small
grammar (`expand`: alternatives and optional parts) with a long tail: each
session's speakers have an `Idiolect` (verbosity, fillers, discourse markers,
preferred phrasings, how they address each other), ELD adds reasons,
narratives and off-task remarks, both sides repair what they did not hear,
descriptors and sub-locations outside the inventory appear ("the big tea mug",
"the top drawer"), and disfluency clusters where ELD searches her memory or
corrects. The acts of ambiguous forms follow the context (docs/ANNOTATION.md,
"Spoken-interaction conventions"), and annotation noise is higher for short and
long turns. The `{speaker}-utt` tier holds recogniser-like output (`_recognise`:
confusable words substituted at `p_asr_error`), the clean transcript is kept in
`{speaker}-utt-clean`. Each session draws from numpy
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
Nothing comes from the conversation at this level: a bare "there" / "in
there" / "here" with no gesture of the speaker ("yes in there", "is it
there?", "it should be there, the white plate" about the place HEL just
searched) gets no explicit location. A move without words (a silent gesture)
has no ref annotation; `object=` is written whenever both type and colour are
annotated.

The same tier also holds the intent level (`intended_referents`): what the
speaker meant, resolved in context, written `key~value` beside the explicit
`key=value` (docs/ANNOTATION.md). A meant type or colour the words leave open
is added when the words refer to an object without naming that slot ("the red
one", "the red", "it", "that one": ellipsis and anaphora), a meant location
when they say "there" / "here"; what a pronoun or deictic refers to in the
dialogue (`anaphor`: the object HEL shows for "yes that's it" / "no, not that
one", the place HEL opened for "no, not there") is added when the words hold
one. An explicit value is always part of the intent.

    corpus-tools synth --out DIR [--sessions N --seed S | --preset fixture|paper|ood] [--config YAML]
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
from difflib import SequenceMatcher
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
from corpus_tools.corpus.realism import lexical_measures, utterance_frame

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
    tasks_per_session: tuple[int, int] = (6, 10)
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
    style: str = "home"                  # "home" (paper) or "ood": the held-out style (other idiolects)
    frame_concentration: float = 1.0     # Dirichlet concentration of a speaker's preference over phrasings
    p_descriptor: float = 0.15           # an object NP gets a descriptor outside the inventory ("big", "tea")
    p_sublocation: float = 0.15          # a location gets a sub-location ("top drawer")
    p_point_slip: float = 0.5            # ELD names the colour while her pointing lands on a neighbour
    p_landmark: float = 0.3              # ELD places the object by a landmark ("next to the plates")
    p_narrative: float = 0.7             # ELD adds a narrative or a reason (scaled by her verbosity)
    p_off_task: float = 0.25             # ELD makes an off-task remark while HEL searches
    p_self_talk: float = 0.25            # a guessing ELD talks to herself before answering
    p_hear_repair: float = 0.06          # HEL asks ELD to repeat ("sorry, where?")
    p_confirm: float = 1.0               # after a failed search for a misheard type/colour, HEL asks to confirm
    #                                      (0 gives the generator without confirmations, draw for draw)
    p_eld_repair: float = 0.04           # ELD asks HEL to repeat a question ("pardon?")
    p_abandon: float = 0.05              # ELD abandons her first request and restarts
    p_backchannel: float = 0.5           # HEL backchannels ("mhm") during a long ELD turn, overlapping it
    p_asr_error: float = 0.064           # an utterance's recogniser output has a serious error (the text tier)
    p_asr_minor: float = 0.5             # the recogniser drops a filler or fragment (per filler/fragment)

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
        if self.style not in ("home", "ood") or self.frame_concentration <= 0:
            raise ValueError(f"style must be home or ood and frame_concentration > 0, got {self.style!r}, "
                             f"{self.frame_concentration}")
        if self.words_per_second <= 0 or self.max_moves_per_task < 12:
            raise ValueError("words_per_second must be > 0 and max_moves_per_task >= 12")


#: Named parameter sets. `fixture` is tiny and raises rare phenomena so each occurs at least once.
PRESETS: dict[str, SynthConfig] = {
    "paper": SynthConfig(),
    "ood": SynthConfig(n_sessions=16, style="ood", frame_concentration=0.5, p_narrative=0.8, p_off_task=0.35,
                       p_landmark=0.4, p_asr_error=0.1),
    "fixture": SynthConfig(n_sessions=5, tasks_per_session=(5, 6), opening_mix=(0.35, 0.15, 0.3, 0.2),
                           p_attr_with_type=0.3, p_give_up=0.35, p_give_up_repair=0.1,
                           p_eld_ho=0.6, p_mishear=0.2, p_hel_guess_colour=0.95, p_eld_query=0.15,
                           p_disfluency=0.15, p_repair=0.2, da_noise=0.05, p_hear_repair=0.15,
                           p_eld_repair=0.15, p_abandon=0.15, p_asr_error=0.12),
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
    `intent` the intent-level ones (`refs` plus those resolved from the context),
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
    text_clean: str | None = None
    intent: Mapping[str, str] = field(default_factory=dict)

    @property
    def ref_value(self) -> str | None:
        """The `{speaker}-ref` annotation value (`key=value` explicit, `key~value` resolved from the
        context), or None when the utterance refers to nothing."""
        parts = [f"{k}{'=' if self.refs.get(k) == v else '~'}{v}" for k in REF_KEYS
                 if (v := {**self.intent, **self.refs}.get(k)) is not None]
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

#: A phrase: (template, dialogue act, or acts by context: (initiative act, answering act)).
#: Templates are a small grammar: `[a|b|c]` picks one alternative (`[a|]` is optional, groups
#: nest), `{slot}` is filled by the dialogue model. See `expand`.
Phrase = tuple[str, "str | tuple[str, ...]"]

#: Short forms every speaker uses for readiness, receipt and yes-answers alike: the act is decided
#: by the context (docs/ANNOTATION.md, "Acts decided by context"), not by the words.
SHORT_YES = ("okay", "alright", "right", "yeah", "yes", "mhm", "uh-huh", "sure", "good", "fine", "okay then",
             "right then", "alright then", "yep", "okay good", "yes okay", "oh okay", "okay yeah")
ELD_READY = SHORT_YES + ("okay so", "so", "now", "okay now", "next", "okay um", "well okay", "and now",
                         "right so", "okay next one", "now then", "oh now", "okay let's see")
ELD_POLITE = ("please", "for me", "please dear", "if you would", "for me please", "would you", "love")
#: Things in the home outside the inventory (landmarks, off-task talk, narrative).
THINGS = ("the kettle", "the toaster", "the biscuit tin", "the sugar", "the tea bags", "the jam jar",
          "the bread bin", "the radio", "the fruit bowl", "the salt", "the napkins", "the tins", "the pans",
          "the glasses", "the tea towels", "the flowers", "the post", "the medicine box", "the coffee pot",
          "the honey", "the flour", "the candles", "the batteries", "the keys", "the newspapers", "the photos",
          "the sewing box", "the pepper", "the cereal", "the rice", "the pasta", "the teapot", "the vase",
          "the cookbook", "the scissors", "the torch", "the plant", "the clock", "the matches", "the oven gloves")
PEOPLE = ("my daughter", "my son", "my granddaughter", "my grandson", "my neighbour", "the cleaner", "the nurse",
          "my sister", "my husband", "the carer", "Maria", "Peter", "my friend Anne", "the lady from next door",
          "my brother", "my niece", "my nephew", "the doctor", "the postman", "Susan", "Robert", "Helen", "Michael",
          "my cousin", "the boy from upstairs", "my daughter-in-law", "the girl from the church", "Klaus", "Ingrid",
          "my old friend Rose", "the man from the council", "the home help", "my sister-in-law", "our vicar")
WHEN = ("yesterday", "last night", "this morning", "the other day", "last week", "on sunday", "after lunch",
        "before dinner", "this afternoon", "last weekend", "on tuesday", "after breakfast", "a while ago",
        "on monday", "on wednesday", "on thursday", "on friday", "on saturday", "two days ago", "at christmas",
        "at easter", "last month", "in the summer", "before the holidays", "when it was raining", "this week",
        "the day before yesterday", "a few days ago", "at the weekend", "first thing today")
FOODS = ("tea", "coffee", "cocoa", "soup", "porridge", "toast", "sandwiches", "pancakes", "an omelette", "stew",
         "rice", "fish", "chicken", "biscuits", "scones", "jam", "marmalade", "cheese", "yoghurt", "muesli",
         "cornflakes", "apples", "bananas", "oranges", "grapes", "plums", "cherries", "carrots", "potatoes", "peas",
         "cabbage", "beetroot", "lentils", "noodles", "dumplings", "sausages", "ham", "eggs", "bacon", "muffins",
         "crumpets", "trifle", "custard", "pudding", "strudel", "gingerbread", "lemonade", "cider", "sherry",
         "goulash", "risotto", "pie", "quiche", "salmon", "mushrooms", "spinach", "cucumber", "honey cake")
PLACES = ("shops", "market", "doctor", "pharmacy", "post office", "hairdresser", "bakery", "church", "library",
          "butcher", "dentist", "garden centre", "bank", "town hall", "swimming pool", "cinema", "park", "cemetery",
          "hospital", "supermarket", "florist", "community centre", "day centre", "train station", "chemist",
          "optician", "museum", "allotment", "village hall", "choir practice", "bingo", "physiotherapist")
ACTIVITY = ("came back from the {place}", "went to the {place}", "[made|had|cooked|ate] {food}",
            "[bought|got|brought home] [some |]{food} [from the {place}|]",
            "did the [dishes|washing up|laundry|ironing|shopping|crossword|hoovering|dusting]",
            "[watered|cleaned|trimmed] the [plants|windows|kitchen|hedge|roses|balcony]",
            "was [tidying up|cooking|baking a cake|cleaning|sorting the cupboards|putting the shopping away|"
            "knitting|reading|writing letters|watching television|listening to the radio]",
            "had [visitors|guests|the family round|my tea|a nap|a bath|a phone call]",
            "[emptied|filled|unpacked] the [dishwasher|shopping bags|boxes|basket]",
            "[fed|walked] the [cat|dog|birds]", "went [for a walk|to bed early|to the garden|out for lunch]")
NARRATIVE = (
    "[I think|I'm pretty sure|if I remember right|I believe|as far as I know|] {who} [put|left|stuck|tidied|popped] it "
    "[away|back|] {loc} when [I|we|she|he] {activity} {when}",
    "{who} [was here|came round|came over|visited|dropped by] {when} and [she|he] [always|usually|] [puts|tidies|"
    "keeps] things {loc}",
    "I [had|used] it {when} when I {activity}[, and then I put it {loc}|]",
    "[we|I] [always|usually|normally] keep [those|them|that kind of thing|all of those] {loc}[, next to {thing}|]",
    "[last time|the last time] I [saw|had|used] it [it was|I think it was] {loc}",
    "[after|before] I {activity} I [must have|probably|might have] [put|left] it {loc}",
    "{who} [said|told me] [she|he] [put|left] it {loc}[ {when}|]",
    "it [lives|belongs|goes] {loc}[, with {thing}| with the others|]",
    "I [remember|know] [putting|leaving] it {loc} {when}",
)
NARRATIVE_NO_LOC = (
    "I [had|used] it {when} when I {activity}", "{who} [gave|brought|bought] it [for|to] me {when}",
    "I [always|usually|normally] use it when I {activity}", "I haven't [seen|had|used] it since {when}",
    "{who} [used|borrowed|washed] it {when}",
)
REASONS = (
    "I [want|need|would like] to [make|have] [some|a cup of|a bit of|a little] [tea|coffee|cocoa|soup|juice|water|"
    "milk|lemonade|porridge]", "I [want|need] it for [the|my] {food}", "I'm [having|making] {food} [later|now|tonight]",
    "{who} is [coming over|coming round|visiting] [later|this afternoon|tonight|for tea|for dinner|tomorrow]",
    "I [need|want] it for [my pills|my medicine|the soup|my breakfast|the cake|the garden|my tea|dinner|the dog|"
    "the grandchildren|my vitamins|the salad|the picnic]",
    "[mine|the other one] is [dirty|broken|in the dishwasher|chipped|still in the sink|cracked|lost]",
    "I [want|like] to [use|have] the [nice|good|old|usual|same|favourite] one [today|for once|again|]",
    "I'm [making|getting] [lunch|dinner|breakfast|a snack|things ready|a pudding] [for {who}|now|]",
    "[the doctor|the nurse] [said|told me] I [should|must] [drink more water|take my tablets|eat something]",
    "[we're|I'm] [having|planning] a [little party|picnic|birthday tea|card game] [later|tomorrow|on sunday]",
)
OFF_TASK = (
    "[oh|well|you know|] it's [so|really|very|quite|] [cold|warm|hot|dark|chilly|sunny|windy|rainy|foggy|grey|humid] "
    "[today|in here|outside|this week|again]",
    "[oh|] my [knees|back|hands|eyes|feet|shoulders|hips|wrists] [are|have been] [bad|aching|sore|playing up|stiff] "
    "[today|again|this week|lately]",
    "[did you|have you] [see|seen|hear|heard] the [news|weather forecast|football|quiz show|concert|election results] "
    "[last night|today|this morning|]",
    "{who} [phoned|called|rang|wrote] {when}[, she's doing fine|, he's very busy|, they're on holiday|]",
    "[I must|I need to|I should] [water the plants|call {who}|go to the [shops|doctor|bank|optician]|write to {who}|"
    "pay the bills|book a taxi] [later|tomorrow|this week|soon]",
    "[oh|] the [garden|kitchen|window|floor|hallway|bathroom|attic|garage] [needs|could do with] [cleaning|a tidy|"
    "some work|watering|painting]",
    "[oh|] I [nearly|almost] forgot[, it's|] {who}'s birthday [next week|on friday|soon|tomorrow]",
    "[this|that] [reminds me|makes me think] of {who}", "{who} [brought|made|sent] [me|us] {food} {when}",
    "[I was|we were] at the {place} {when}[, it was [very busy|so crowded|closed|lovely]|]",
    "[the|my] [cat|dog|budgie|goldfish|tortoise] [is|has been] [sleeping|hiding|miaowing|barking|eating] "
    "[all day|all morning|a lot|again]",
    "[my|the] [television|telephone|radio|heating|washing machine|fridge|doorbell] [is|has been] [broken|making "
    "noises|playing up|very loud] [again|lately|since monday|]",
    "[we|I] [used to|always] [go|went] to [the seaside|the mountains|the lake|Italy|Spain|Scotland] [every summer|"
    "for our holidays|when the children were small]",
    "[my|the] [grandchildren|neighbours|nieces] [are|were] [coming|visiting|staying] [at the weekend|for "
    "christmas|next month]",
    "[oh|] [these|those] [tomatoes|roses|apples|strawberries|beans] [are|were] [lovely|growing well|very "
    "expensive|from the market]",
)
ELD_SELF_TALK = ("now where did I put it", "let me think", "[hmm|oh|] where [was|is] it [now|again|]",
                 "[oh|hmm|] what was it [called|again|now]", "[now|] let me see", "[hmm|um|] I'm trying to remember",
                 "[oh dear|oh|] my memory", "[wait|hang on|hold on] [a second|a minute|a moment|]")
ELD_ABANDON = ("[can|could] you [get|find|bring] me the", "I [need|want] the", "where's my", "look in the",
               "I think it's in the", "is it")
ELD_ABANDON_LINK = ("no wait", "actually", "hang on", "sorry", "oh no", "I mean", "no", "wait")
ELD_OPEN_OBJECT: tuple[Phrase, ...] = (
    ("[can|could|would] you [please|maybe|] [get|bring|fetch|find|grab|pass] me {np}[ please| for me|]", "instruct"),
    ("[get|bring|fetch|find] me {np}[ please| would you| for me|]", "instruct"),
    ("I'd [like|love] {np}[ please| now|]", "instruct"),
    ("I [need|want] {np}[ please| now| again|]", "instruct"),
    ("I'm [looking for|trying to find|after|missing] {np}", "explain"),
    ("could I [have|get] {np}[ please|]", "instruct"),
    ("[can|would] you give me {np}[ please|]", "instruct"),
    ("I need you to [find|get|look for] {np}", "instruct"),
    ("[do you think you|would you mind if you|] could [get|find] {np} for me", "instruct"),
    ("[I was wondering|I wonder] if you could [get|find|bring] me {np}", "instruct"),
    ("[there's|I have] {np} [somewhere|around here|here somewhere] [I need|I want|that I need]", "explain"),
    ("[help me find|see if you can find] {np}", "instruct"),
)
ELD_LOC_SUFFIX = ("from {locn}", "{loc}", ", it's {loc}", ", the one {loc}", "out of {locn}", ", {loc}",
                  "[which is|that's|it's] [kept|sitting|] {loc}")
ELD_LOC_SUFFIX_GUESS = (", I think it's {loc}", ", maybe {loc}", ", it should be {loc}", "from {locn} I think",
                        ", probably {loc}", ", it [could|might] be {loc}", ", [I'd say|I guess] {loc}",
                        ", I [last|] saw it {loc}[ I think|]")
ELD_OPEN_LOC_ONLY: tuple[Phrase, ...] = (
    ("[can|could] you get me something [from|out of] {locn}", "instruct"),
    ("[could|would] you [look|have a look] {loc} for me", "instruct"),
    ("there's something {loc} [I need|I want|for me]", "explain"),
    ("I need something from {locn}", "instruct"), ("[can|could] you open {locn}[ please|]", "instruct"),
    ("[check|look in] {locn} for me", "instruct"), ("would you get something out of {locn}", "instruct"),
)
ELD_OPEN_NEITHER: tuple[Phrase, ...] = (
    ("[can|could] you help me find something", "instruct"), ("I need something", "explain"),
    ("[could|would] you get something for me", "instruct"), ("I'm looking for something", "explain"),
    ("can you help me[ please| a moment| for a second|]", "instruct"), ("I [lost|can't find] something", "explain"),
    ("would you help me look for something", "instruct"), ("I want you to get me something", "instruct"),
    ("[I need|I'd like] [your help|a hand] with something", "explain"),
)
ELD_GIVE_OBJECT = ("{np}", "{np}", "{np} please", "I want {np}", "it's {np}", "I'd like {np}", "um {np}",
                   "{np}, I need {np}", "just {np}", "oh {np}", "[I'm after|I need] {np}", "[well|] {np} [I think|]")
ELD_GIVE_ATTR = ("{one}", "{one}", "{attr}", "{one} please", "it's {attr}", "the {attr}", "{attr} one",
                 "{one} I think", "[the|that] {attr} one [please|]", "it's the {attr} one")
ELD_CLARIFY_ATTR = ("{one}", "{one}", "{one} I mean", "I mean {one}", "the {attr}", "{one} please",
                    "[oh|and|] it's {one}", "{one}, not [any|just any] one", "[I want|I need|I'd like] {one}",
                    "[the one that's|the one that is|it's the] {attr} [one|]", "[just|only] {one}[ please|]")
ELD_GIVE_LOC = ("{loc}", "{loc}", "it's {loc}", "{locn}", "it's {loc} I think", "should be {loc}",
                "I put it {loc}", "look {loc}", "{loc} there", "[I keep it|it lives|it's always] {loc}")
ELD_GIVE_LOC_GUESS = ("I think it's {loc}", "maybe {loc}", "probably {loc}", "try {locn}", "{loc} maybe",
                      "I guess {loc}", "it might be {loc}", "[hmm|um|well] [maybe|perhaps] {loc}",
                      "[could be|might be] {loc}[, I'm not sure| I think|]")
ELD_DONT_KNOW: tuple[Phrase, ...] = (
    ("I don't know", ("explain", "reply-w")), ("I'm not [sure|certain]", ("explain", "reply-w")),
    ("I don't remember", ("explain", "reply-w")), ("[no idea|no clue]", ("explain", "reply-w")),
    ("I forgot where I put it", ("explain", "reply-w")), ("[hmm|oh] I [don't|really don't] know", ("explain", "reply-w")),
    ("I [can't|cannot] remember [where|now|]", ("explain", "reply-w")),
)
ELD_DEICTIC_LOC = ("over there", "in there", "there", "that one over there", "right there", "[in|up|down] there",
                   "[that|this] one")
ELD_DEICTIC_OBJ = ("that one", "[that|this|the] one [there|here|over there|I'm pointing at|on the left|"
                   "on the right|at the back|in front|in the middle|at the end|at the side|]",
                   "[that|this] [one|] [there|here], [yes|please|]", "[no|] [this|that|the] one [right |]there",
                   "[that|this] [thing|one] [there|here] [please|]", "[give me|I want|I mean] [that|this] one")
ELD_YES = SHORT_YES + ("yes that's it", "that's the one", "yes please", "that's it", "yeah that one", "yes yes",
                       "[yes|yeah] [that's|that is] [it|the one|right]", "[lovely|perfect|great] that's it")
ELD_YES_LOC = SHORT_YES + ("yes in there", "that's right", "[yes|yeah] [in|that] [there|one]")
ELD_NO = ("no", "nope", "no not that one", "no that's not it", "not that", "no no", "hmm no",
          "[no|oh no] [not that|that's not] [one|it|the one]")
ELD_NO_LOC = ("no", "no not there", "nope", "not there", "no no", "[no|oh no] not [there|that one]")
ELD_NOT_THERE = ("{loc}, not {wrong}", "it's {loc}, not {wrong}", "I said {loc}, not {wrong}",
                 "not {wrong}, {loc}", "[no|] {loc}[ I said|], not {wrong}")
ELD_NAMED_DEIXIS = ("{one} there", "that one, {one}", "{one}, that one", "[this|that] one, {one}", "{one} [here|there]")
ELD_CLARIFY_X = ("{x}", "{x}", "{x} please", "I [said|meant|wanted] {x}", "[it's|I need|I want] {x}",
                 "[no|] {x}[, that one| I said|]", "[I'm after|I was asking for] {x}")
ELD_NO_CORRECT = ("no, {x}", "no {x}", "no no {x}", "no, I said {x}", "not that one, {x}", "no I mean {x}",
                  "[no|oh no] [sorry|], {x}")
ELD_THANKS = ("thank you", "thanks", "great thank you", "thank you very much", "oh good thanks", "perfect",
              "thank you dear", "lovely thanks", "[oh|] [lovely|wonderful|brilliant|great] [thanks|thank you|]",
              "[that's|that is] [lovely|kind|great|perfect][, thank you|, thanks|]",
              "[thank you|thanks] [so much|a lot|very much], [that's the one|that's it|that's lovely]",
              "[oh|ah] [finally|there it is|good], [thank you|thanks]")
ELD_ACK = SHORT_YES
ELD_REGUESS: tuple[Phrase, ...] = (
    ("{loc}", "explain"), ("{loc} maybe", "explain"), ("maybe {loc}", "explain"),
    ("maybe it's {loc} then", "explain"), ("try {locn}", "instruct"), ("then it must be {loc}", "explain"),
    ("oh maybe I put it {loc}", "explain"), ("look {loc}", "instruct"), ("hmm try {locn} then", "instruct"),
    ("could be {loc}", "explain"), ("then {loc}", "instruct"), ("[have a look|look] {loc} [then|instead|]", "instruct"),
    ("[oh|hmm|well] [perhaps|maybe] {loc} [then|after all|]", "explain"),
)
ELD_TELL_LOC: tuple[Phrase, ...] = (
    ("{loc}", "explain"), ("{locn}", "explain"), ("it's {loc}", "explain"), ("oh it's {loc}", "explain"), ("no it's {loc}", "explain"),
    ("it's not there, it's {loc}", "explain"), ("check {locn}", "instruct"), ("look {loc}", "instruct"),
    ("[it's|I keep it] {loc} [actually|you know|]", "explain"), ("[try|look in] {locn} [instead|]", "instruct"),
)
ELD_GIVE_UP: tuple[Phrase, ...] = (
    ("never mind, forget it", "instruct"), ("oh forget it", "instruct"), ("never mind", "instruct"),
    ("it doesn't matter, leave it", "explain"), ("let's forget it", "instruct"),
    ("forget about it, it's not important", "explain"), ("[oh|well] [leave it|don't worry]", "instruct"),
)
ELD_QUERY_YN = ("do you see it?", "did you find it?", "is it there?", "can you see it?", "anything?",
                "is it in there?", "have you got it?", "[any luck|found it]?", "[can|do] you find it?",
                "[is it|is there one] [in there|there][ then|]?", "[have you|did you] [found|find] [it|anything] [yet|]?")
ELD_QUERY_W = ("what's in there?", "what do you see?", "what else is there?", "what have you got there?",
               "what's there?", "what [can|do] you see [in there|]?", "what [else |][have you found|is in there]?")
ELD_ALIGN = ("you see it?", "okay?", "got it?", "you know which one?", "see?", "alright?", "[you see|see] what I mean?")
ELD_CHECK = ("is that {one}?", "that's {np}, right?", "is that {np}?", "that's {one}?", "the {attr}?",
             "[is that|that's] the {attr} one?")
ELD_CLARIFY_OTHER = ("the other one", "the other one there", "that other one", "the one next to it",
                     "[no|] the other one", "[not that|] the one [beside|behind|next to] it")
ELD_OPEN_SELF = ("it's in here", "here, look", "in here", "it's right here", "look in here", "[look|see] it's here")
#: Open repair initiators ("pardon?"): a query-w for the content again (docs/ANNOTATION.md).
REPAIR_OPEN = ("pardon?", "sorry?", "what?", "sorry, what?", "what did you say?", "say that again?",
               "sorry, I didn't [catch|hear] that", "come again?", "[sorry|] what was that?")
HEL_REPAIR_LOC = ("sorry, where?", "where did you say?", "where was it?", "sorry, where was that?",
                  "pardon, where?", "where [again|did you say it was]?")
HEL_REPAIR_OBJ = REPAIR_OPEN + ("the what?", "which one did you say?", "sorry, the what?", "what was it you wanted?")
ELD_REPEAT = ("{x}", "{x}", "I said {x}", "{x}, I said", "[oh|] {x}")

HEL_READY = SHORT_YES + ("so", "okay so", "right so", "let's see")
HEL_ASK_OBJECT: tuple[Phrase, ...] = (
    ("what are [you|we] looking for[ then| today|]?", "query-w"), ("what do you need[ then| today|]?", "query-w"),
    ("what can I [get|find|bring] you?", "query-w"), ("what is it[ you need| you want|]?", "query-w"),
    ("what would you like[ me to get| me to find|]?", "query-w"), ("what should I [get|find|look for]?", "query-w"),
    ("what do you want me to [get|find|fetch]?", "query-w"), ("[sure|of course|okay], what is it?", "query-w"),
    ("[and|so] what [is it|do you need]?", "query-w"), ("what [can I do for you|are you after]?", "query-w"),
)
HEL_ASK_ATTR = ("which one?", "which colour?", "what colour is it?", "which {type}?", "what colour?",
                "which one do you want?", "what colour {type}?", "the what?", "[which|what] colour is the {type}?",
                "there are [a few|several|two|some], which one?", "which {type} [do you mean|do you want]?")
HEL_ASK_LOC = ("where is it?", "where should I look[ then| first|]?", "where do you [keep|usually keep] it?",
               "and where is that?", "where would it be[ then|]?", "where did you [put|leave] it?", "okay where?",
               "where can I find it?", "where is the {type}[ then|]?", "and where?", "where do I look?",
               "[okay|] where [is it|would I find it][ then|]?", "[any idea|do you know] where it [is|could be]?")
HEL_ASK_LOC_AGAIN = ("where else[ then|]?", "where else could it be?", "where else should I look?",
                     "so where is it then?", "where else do you keep it?", "[okay|hmm] where else?",
                     "[any other|another] idea where it [is|could be]?", "where [else |]might it be?")
HEL_VERIFY_TYPE: tuple[Phrase, ...] = (
    ("{np}?", "check"), ("{np}, right?", "check"), ("you want {np}?", "query-yn"), ("so {np}?", "check"),
    ("did you say {np}?", "query-yn"), ("{np} you said?", "check"), ("you mean {np}?", "check"),
)
HEL_VERIFY_LOC: tuple[Phrase, ...] = (
    ("[in here|in this one|in there][, you mean|, right| then|]?", "check"), ("this one?", "check"),
    ("{locn}[, right| you said|]?", "check"), ("is it in [here|this one|there][ then|]?", "query-yn"),
    ("here?", ("check", "align")), ("[this|that] {locw}[, right|]?", "check"), ("you mean [here|in here]?", "align"),
    ("{loc}[ you said| then|]?", "check"), ("[is it|would it be] {loc}[ then|]?", "query-yn"),
    ("here, right?", "align"), ("this one, you mean?", "align"), ("over here?", ("check", "align")),
    ("you mean this {locw}?", "align"), ("[should I look|do I look] [in here|in this one|{loc}]?", "query-yn"),
)
HEL_OPEN_TALK: tuple[Phrase, ...] = (
    ("[let me|I'll|I will|let's] [look|have a look|check|see][ {loc}| in here| now| for you|]", "explain"),
    ("[okay|right|alright] [let's see|let me see|let me have a look][ then| here|]", ("explain", "acknowledge")),
    ("[I'll|let me] [open|try|check] {locn}[ then| first| for you|]", "explain"),
    ("[let's see|hmm|right] what [do we have|have we got|is] [in here|here]", "explain"),
    ("okay", "acknowledge"), ("alright", "acknowledge"), ("sure", "acknowledge"),
    ("[one moment|just a second|hang on][, let me look|, I'm looking|]", "explain"),
    ("[okay|sure|right] [I'll have a look|I'm looking|let me look]", ("explain", "acknowledge")),
)
#: HEL's confirmation of a confusable word after a failed search ({alt}: the value asked about, {heard}: what
#: HEL heard); answered "yes" (reply-y) or "no, the red one" (reply-n), never misheard again.
HEL_CONFIRM: tuple[Phrase, ...] = (
    ("sorry, was it {alt}?", "check"), ("{heard}? or did you say {alt}?", "check"), ("did you say {alt}?", "query-yn"),
    ("I can't see {heard}, did you say {alt}?", "query-yn"), ("{alt}, did you say?", "check"),
    ("hang on, {alt}? not {heard}?", "check"), ("[oh|hmm] was that {alt}?", "check"),
)
ELD_CONFIRM_YES = SHORT_YES + ("yes, {x}", "that's right, {x}", "yeah {x}", "yes please", "[yes|right|mhm] {x}")
ELD_CONFIRM_NO = ("no, {x}", "no, I said {x}", "no no, {x}", "[no|] {x}")
HEL_NOT_HERE: tuple[Phrase, ...] = (
    ("[it's|it is] not [here|in here|in this one][, I'm afraid|, sorry|]", "explain"),
    ("I [don't|can't] see [it|one|any][ in here| here|, sorry|]", "explain"),
    ("there's no {type} [in here|here|in this one]", "explain"), ("[nothing|there's nothing] [here|in here]", "explain"),
    ("[hmm|no|oh] [it's not|nothing] in here", "explain"), ("I can't find [it|one|anything like that][ here|]", "explain"),
    ("no {type} [here|in here|anywhere here]", "explain"), ("it's not {loc}[, sorry|, I'm afraid|]", "explain"),
    ("no, not here", ("explain", "reply-n")), ("[there's|I see] [only|just] {thing} [in here|here]", "explain"),
    ("[no luck|no joy] [here|in here|]", "explain"),
    ("I [looked|checked] [everywhere|all over|properly] [in here|here], [nothing|it's not here]", "explain"),
)
HEL_SHOW_PLAIN: tuple[Phrase, ...] = (
    ("[this one|this|this one here|this here|that one]?", ("query-yn", "check")),
    ("[is it|is this|would it be] [this one|this|this one here|the one here][ then| maybe|]?", "query-yn"),
    ("[how about|what about] [this one|this|this one here][ then|]?", "query-yn"),
    ("you mean [this one|this|this one here|this here|the one I'm holding]?", "check"),
    ("[this one|this|this here], [right|yes|correct|is it|isn't it]?", "check"),
    ("[like this|something like this|this kind of thing|one like this]?", "query-yn"),
    ("[is this|is that] [the one|it|what you want|what you mean|what you're looking for|yours]?", "query-yn"),
    ("[I found|I've got|here's] [this one|one|something], is [this|that] [it|the one|right]?", "query-yn"),
    ("[so|and|okay] [this one|this]?", "check"), ("[do you mean|was it] [this one|this]?", "query-yn"),
)
HEL_SHOW_NAMED: tuple[Phrase, ...] = (
    ("{np}[, right|, yes| then|]?", "check"), ("[is this|is it|would this be] {np}[ then| you mean|]?", "query-yn"),
    ("[this|that] {type}[, right|]?", "check"), ("is it [this|the] {attr} one[ then|]?", "query-yn"),
    ("{one}[, you mean|, right|]?", "check"),
    ("[I've got|here's|I found] {np}, [is that it|is that the one|is that right]?", "query-yn"),
)
HEL_TAKEOUT_TALK: tuple[Phrase, ...] = (
    ("let's see", "explain"), ("[here's|there's] {a_np}[ here| in here|]", "explain"),
    ("I've [got|found] {a_np}", "explain"), ("there's one", "explain"), ("okay there", "explain"),
    ("let me [get|take] it [out|]", "explain"), ("[oh|ah] [I see one|there's something]", "explain"),
)
HEL_HANDOVER: tuple[Phrase, ...] = (
    ("here you go", ("explain", "acknowledge")), ("here you are[ then| now|]", "acknowledge"),
    ("there you [go|are][ then|]", "acknowledge"), ("here it is[ then| now|]", "explain"), ("here", "acknowledge"),
    ("here's your {type}[ then|]", "explain"), ("[this is|there's] your {type}", "explain"),
    ("[found it|got it], here you [go|are]", "explain"),
)
HEL_PUTBACK: tuple[Phrase, ...] = (
    ("[sorry|oh sorry|my mistake|oops]", "acknowledge"), ("oh okay", "acknowledge"),
    ("I'll put it back[ then|]", "explain"), ("[okay|alright] not this one[ then|]", "acknowledge"),
    ("alright", "acknowledge"), ("[back it goes|I'll put this away]", "explain"),
)
HEL_ACK = SHORT_YES + ("got it", "okay {np}", "all right", "okay sure", "[okay|right|alright], {np}",
                       "[okay|sure] I'll [look|find it|have a look]", "[right|okay] [I see|understood]")
HEL_BACKCHANNEL = ("mhm", "uh-huh", "yeah", "right", "okay", "oh", "I see", "ah")
HEL_OFF_TASK_REPLY = ("oh really", "oh dear", "I see", "oh that's nice", "mhm", "yes", "oh no", "right",
                      "[oh|] [is that so|how nice|that's good|that's a shame|how lovely]",
                      "[oh|] [I hope|let's hope] [it gets better|it's fine|so]", "[yes|mm] [indeed|it is|I know]")
HEL_WELCOME = ("you're welcome", "no problem", "sure", "my pleasure", "you're welcome dear", "anytime",
               "[no problem|not at all|don't mention it][ at all|]", "[glad|happy] to help")
HEL_YES = ("yes", "yeah", "yes I see it", "yep", "got it", "uh-huh", "[yes|yeah] [I've got it|I found it|it's here]")
HEL_NOT_YET = ("not yet", "no", "no not yet", "hmm no", "nope", "not yet, wait", "[no|not] [yet|so far][, still looking|]")
HEL_DESCRIBE = ("there's {a_np}", "I see {a_np}", "there are some things here, {a_np}",
                "{a_np} and some other things", "just {a_np}", "{a_np} and {thing}", "[I can see|I've got] {a_np}[ here|]")
HEL_SORRY = ("okay, sorry", "alright, sorry about that", "okay", "sorry I couldn't find it", "oh okay")

FILLERS = ("uh", "um", "well", "hmm", "so", "oh", "er", "you know", "I mean", "like", "let's see")
#: Safe word-for-word variants (`_Talk._paraphrase`); scene words are never varied.
LEXICON: dict[str, tuple[str, ...]] = {
    "get": ("fetch", "grab", "bring"), "think": ("reckon", "guess", "believe", "suppose"),
    "maybe": ("perhaps", "possibly"), "probably": ("most likely", "surely"), "need": ("need", "want"),
    "always": ("usually", "normally", "always"), "very": ("really", "ever so", "so"),
    "remember": ("recall", "remember"), "sure": ("certain", "sure"), "help": ("help", "assist"),
}
#: Adverbs a speaker slips in after a pronoun or copula ("could you just", "it's probably").
_SUBJECT_ADVERBS = ("just", "actually", "really", "also", "probably", "definitely", "still", "usually")
ADVERB_AFTER: dict[str, tuple[str, ...]] = {
    "you": ("just", "maybe", "please", "perhaps", "quickly", "also", "kindly"),
    "i": _SUBJECT_ADVERBS + ("honestly", "only"), "it's": _SUBJECT_ADVERBS + ("maybe", "normally", "always"),
    "it": ("just", "probably", "really", "still", "maybe"), "that's": ("just", "actually", "really", "definitely"),
    "there's": ("just", "only", "actually", "also", "probably"), "is": ("probably", "maybe", "really", "actually"),
    "was": ("probably", "definitely", "actually", "still"), "we": ("just", "usually", "always", "normally"),
}
#: Discourse markers a speaker opens turns with (three per speaker and session).
MARKERS = ("okay", "so", "right", "well", "now", "and", "oh", "alright", "ah", "then", "erm", "mm", "yes")
#: How HEL addresses ELD, and ELD HEL, in one session (drawn per session).
ELD_NAMES = ("Margaret", "Mrs Jones", "Anna", "Mr Brown", "Elsie", "Mrs Weber", "Frank", "Dorothy", "Mr Meyer",
             "Edith", "Hans", "Mrs Clarke", "Ruth", "George", "Mrs Patel", "Walter", "Irene", "Mr Novak", "Agnes",
             "Mrs Lopez", "Harold", "Gisela", "Mr Evans", "Hilda", "Mrs Schmidt", "Arthur", "Betty", "Mr Kowalski",
             "Greta", "Mrs Rossi", "Albert", "Martha", "Mr Dubois", "Vera", "Mrs Hughes", "Ernest")
HEL_NAMES = ("dear", "love", "Tom", "Sarah", "Lisa", "Jan", "Mark", "Julia", "Ben", "Kate", "Paul", "Eva", "Nina",
             "Max", "Sophie", "David", "Laura", "Chris", "Emma", "Lukas", "Hannah", "Sam", "Mia", "Daniel")
#: Out-of-inventory descriptors of objects (not annotated: they name no inventory value).
SIZES = ("big", "little", "small", "large", "tall", "old", "new", "nice", "good")
USES: dict[str, tuple[str, ...]] = {
    "cup": ("tea", "coffee", "china", "plastic"), "ball": ("tennis", "rubber", "bouncy", "soft"),
    "bottle": ("water", "juice", "milk", "glass", "plastic"), "plate": ("dinner", "side", "cake", "china"),
    "spoon": ("tea", "soup", "dessert", "wooden", "metal"),
}
#: Sub-locations: out-of-inventory words around the location word ("the top drawer").
SUBLOC_BEFORE = ("top", "bottom", "middle", "second", "left", "right", "kitchen", "big", "little", "upper", "lower")
SUBLOC_AFTER = ("under the sink", "by the window", "next to the fridge", "above the sink", "on the left",
                "on the right", "by the door", "near the cooker", "in the corner")
LOC_PREP_CONTAINER = ("in", "in", "in", "inside", "at the back of", "at the bottom of", "somewhere in", "in the front of",
                      "right in")
LOC_PREP_SURFACE = ("on", "on", "on", "on top of", "at the back of", "at the end of", "somewhere on", "up on",
                    "right on")
LANDMARK_PREP = ("next to", "behind", "beside", "in front of", "near", "under", "by")

# ----------------------------------------------------------------------------- the held-out style

#: The `ood` style's phrase families: the same acts and slots in wording the `home` style never uses
#: (a held-out test of perception, docs/DATA_DICTIONARY.md "Realism report"). `_Talk.pick` swaps a
#: home bank for its family here when `SynthConfig.style` is `ood`.
OOD_OPEN_OBJECT: tuple[Phrase, ...] = (
    ("[I'm after|I'm wanting|I'd be glad of] {np}[ if that's alright| if you don't mind|]", "instruct"),
    ("[would you be so kind as to|might you] [hand|pass|reach] me {np}", "instruct"),
    ("[be a dear and|do me a favour and] [hand|reach|pass] me {np}", "instruct"),
    ("[fancy|how about] [finding|digging out|tracking down] {np} for me", "instruct"),
    ("[where's|where has] {np} [got to|gone|disappeared to]", "explain"),
    ("[I've mislaid|I've misplaced|I can't lay my hands on] {np}", "explain"),
)
OOD_OPEN_LOC_ONLY: tuple[Phrase, ...] = (
    ("[pop|nip] over to {locn} [would you|for me|]", "instruct"),
    ("[there's|I've got] something [tucked away|sitting|hidden] {loc}", "explain"),
    ("[have a rummage|rummage about|dig around] {loc} [would you|for me|]", "instruct"),
)
OOD_OPEN_NEITHER: tuple[Phrase, ...] = (
    ("[could I trouble you|might I ask you] for [a hand|something|a favour]", "instruct"),
    ("[I've mislaid|I'm missing|I've lost track of] [a thing|one of my things|something of mine]", "explain"),
    ("[you couldn't|you wouldn't mind] [help|helping] me [out|a moment|], could you", "instruct"),
)
OOD_GIVE_OBJECT = ("[oh|ah] {np} [of course|naturally|]", "{np} [if you'd be so kind|if you can manage it]",
                   "[it's|I'm after] {np} [you see|mind|]", "[that'd be|that would be] {np}")
OOD_GIVE_LOC = ("[you'll find it|it'll be|it ought to be] {loc}", "{loc} [of course|naturally|as always]",
                "[it sits|it lives|we keep it] {loc} [as a rule|normally|]", "[over|round|up] {loc}")
OOD_GIVE_LOC_GUESS = ("[I'd hazard|my guess would be] {loc}", "[could well be|might just be] {loc}",
                      "[perhaps|possibly] {loc} [if I'm honest|at a guess|]", "[I've a feeling|I fancy] it's {loc}")
OOD_TELL_LOC: tuple[Phrase, ...] = (
    ("[no no|oh no] [you'll find it|it ought to be] {loc}", "explain"),
    ("[have a go|try your luck] {loc}", "instruct"), ("[it's really|it's actually] kept {loc}", "explain"),
)
OOD_REGUESS: tuple[Phrase, ...] = (
    ("[well in that case|in which case] [have a go|try] {loc}", "instruct"),
    ("[it'll have to be|it must surely be] {loc}", "explain"), ("[failing that|otherwise] {loc}", "explain"),
)
OOD_THANKS = ("[much obliged|ta very much|ta|cheers]", "[you're a star|you're an angel|bless you]",
              "[marvellous|splendid|smashing] [ta|thanks|]")
OOD_HEL_ASK_OBJECT: tuple[Phrase, ...] = (
    ("[right|now then] what [are you after|shall I dig out]?", "query-w"),
    ("[and|so] what [is it I'm finding|are we hunting for]?", "query-w"),
    ("what [might you want|would you have me fetch]?", "query-w"),
)
OOD_HEL_ASK_LOC = ("[whereabouts|where abouts] [is it|would it be]?", "where [might|ought] I [try|rummage]?",
                   "where [does it live|is it kept] [usually|as a rule|]?", "[any thoughts on|so] where [to look|it is]?")
OOD_HEL_ASK_ATTR = ("[what shade|which colour] [is yours|would that be]?", "[a particular|any particular] {type}?",
                    "[there's more than one|there are a couple], [which|what colour]?")
OOD_HEL_NOT_HERE: tuple[Phrase, ...] = (
    ("[no sign of it|not a sign of it|no trace] [in here|here|]", "explain"),
    ("[it's not turned up|nothing's turning up] [in here|here]", "explain"),
    ("[I've drawn a blank|no joy at all] [here|in here|]", "explain"),
)
OOD_HEL_OPEN_TALK: tuple[Phrase, ...] = (
    ("[right|okey dokey|righto] [let's have a rummage|I'll dig about]", "explain"),
    ("[I'll|let me] [root around|rummage] {loc}", "explain"), ("righto", "acknowledge"),
)
OOD_HEL_SHOW_PLAIN: tuple[Phrase, ...] = (
    ("[would that be|might it be] [this chap|this fellow|this here]?", "query-yn"),
    ("[this chap|this fellow]?", ("query-yn", "check")), ("[this chap|this fellow] you're after?", "check"),
)
OOD_HEL_HANDOVER: tuple[Phrase, ...] = (
    ("[there we are|there we go|and there it is]", "explain"), ("[all yours|over to you]", "acknowledge"),
    ("[one {type}|your {type}] [coming up|as requested]", "explain"),
)
OOD_HEL_VERIFY_LOC: tuple[Phrase, ...] = (
    ("[in this chap|in this one here][, do you reckon|]?", "check"), ("{locn}[, do you reckon|]?", "check"),
    ("[might it be|would it be] {loc}?", "query-yn"), ("[along here|round here]?", ("check", "align")),
)
OOD_QUERY_YN = ("[any joy|any sign of it]?", "[has it turned up|is it turning up]?", "[found the thing|got it yet]?")
OOD_NARRATIVE = (
    "[it's been|it has been] {loc} [ever since|since] {who} [sorted|rearranged|reorganised] the [kitchen|place] {when}",
    "[knowing me|knowing {who}] it [ended up|wound up] {loc} [after|when] I {activity}",
)
OOD_REASONS = (
    "[I'm expecting|we're expecting] {who} [round|over] [later on|this evening|shortly]",
    "[I've a mind to|I fancy] [have|having|make|making] {food} [in a bit|shortly|later on]",
)

OOD_FAMILIES: dict[tuple[Any, ...], tuple[Any, ...]] = {
    ELD_OPEN_OBJECT: OOD_OPEN_OBJECT, ELD_OPEN_LOC_ONLY: OOD_OPEN_LOC_ONLY, ELD_OPEN_NEITHER: OOD_OPEN_NEITHER,
    ELD_GIVE_OBJECT: OOD_GIVE_OBJECT, ELD_GIVE_LOC: OOD_GIVE_LOC, ELD_GIVE_LOC_GUESS: OOD_GIVE_LOC_GUESS,
    ELD_TELL_LOC: OOD_TELL_LOC, ELD_REGUESS: OOD_REGUESS, ELD_THANKS: OOD_THANKS,
    HEL_ASK_OBJECT: OOD_HEL_ASK_OBJECT, HEL_ASK_LOC: OOD_HEL_ASK_LOC, HEL_ASK_ATTR: OOD_HEL_ASK_ATTR,
    HEL_NOT_HERE: OOD_HEL_NOT_HERE, HEL_OPEN_TALK: OOD_HEL_OPEN_TALK, HEL_SHOW_PLAIN: OOD_HEL_SHOW_PLAIN,
    HEL_HANDOVER: OOD_HEL_HANDOVER, HEL_VERIFY_LOC: OOD_HEL_VERIFY_LOC, ELD_QUERY_YN: OOD_QUERY_YN,
    NARRATIVE: OOD_NARRATIVE, REASONS: OOD_REASONS,
}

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
    overlap: bool = False
    intent: dict[str, str] = field(default_factory=dict)


#: Disfluency scale (`_Talk.finish`) of routine moves, of memory retrieval and of corrections.
ROUTINE, RETRIEVAL, CORRECTION = 0.6, 2.5, 2.0
#: Acts that ask the other speaker something.
QUESTIONS = ("query-w", "query-yn", "check", "align")


@dataclass(frozen=True)
class Idiolect:
    """How one speaker of one session talks: drawn per session, so sessions differ in style.

    `verbosity` scales narrative, reasons and hedges; `fillers` are the
    speaker's own few fillers; `disfluency` scales fillers and false starts;
    `polite` the chance of "please"-like additions; `descriptive` the chance
    of out-of-inventory descriptors and sub-locations. Frame preferences
    (which phrasings of a bank the speaker favours) are drawn lazily by `_Talk`.
    """

    verbosity: float
    fillers: tuple[str, ...]
    disfluency: float
    polite: float
    descriptive: float
    markers: tuple[str, ...]
    marker_rate: float
    name: str
    address_rate: float

    @classmethod
    def draw(cls, rng: np.random.Generator, style: str, speaker: str) -> Idiolect:
        """One speaker's style; `ood` speakers are wordier and more descriptive."""
        shift = 1.5 if style == "ood" else 1.0
        fillers = tuple(str(f) for f in rng.choice(FILLERS, size=3, replace=False))
        markers = tuple(str(f) for f in rng.choice(MARKERS, size=3, replace=False))
        names = ELD_NAMES if speaker == ELD else HEL_NAMES
        return cls(verbosity=float(rng.beta(1.5 * shift, 3.0)), fillers=fillers,
                   disfluency=float(rng.gamma(2.0, 0.5)), polite=float(rng.beta(1.0, 3.0)),
                   descriptive=float(rng.beta(1.5 * shift, 3.0)), markers=markers,
                   marker_rate=float(rng.beta(1.5, 4.0)), name=str(names[int(rng.integers(len(names)))]),
                   address_rate=float(rng.beta(1.0, 6.0)))


_GROUP = re.compile(r"\[([^\[\]]*)\]")


def expand(template: str, rng: np.random.Generator) -> str:
    """Realise a grammar template: each innermost `[a|b|c]` becomes one alternative until none is left."""
    while True:
        m = _GROUP.search(template)
        if m is None:
            break
        options = m.group(1).split("|")
        template = template[:m.start()] + options[int(rng.integers(len(options)))] + template[m.end():]
    return re.sub(r"\s+", " ", template).replace(" ,", ",").replace(" ?", "?").strip()


class _Talk:
    """Turns a phrase template and referents into a transcribed utterance with human variation.

    Per session, each speaker has an `Idiolect` and a preference over the
    phrasings of every bank (a Dirichlet draw on first use), so one session's
    ELD favours "could you fetch me ..." where another's says "I need ...".
    """

    def __init__(self, rng: np.random.Generator, cfg: SynthConfig, inv: Inventory) -> None:
        self.rng, self.cfg, self.inv = rng, cfg, inv
        self.style = {sp: Idiolect.draw(rng, cfg.style, sp) for sp in (ELD, HEL)}
        self._prefs: dict[tuple[Any, ...], np.ndarray] = {}

    def pick(self, seq: Sequence[Any]) -> Any:
        """One item, by this session's preference over `seq`; strings are realised with `expand`."""
        key = tuple(seq)
        if self.cfg.style == "ood":
            key = OOD_FAMILIES.get(key, key)
        if key not in self._prefs:
            self._prefs[key] = self.rng.dirichlet(np.full(len(key), self.cfg.frame_concentration))
        item = key[int(self.rng.choice(len(key), p=self._prefs[key]))]
        return expand(item, self.rng) if isinstance(item, str) else item

    def uniform(self, seq: Sequence[Any]) -> Any:
        return seq[int(self.rng.integers(len(seq)))]

    def chance(self, p: float) -> bool:
        return bool(self.rng.random() < p)

    def word(self, canonical: str, feats: list[str]) -> str:
        syn = self.inv.synonyms.get(canonical, ())
        if syn and self.chance(self.cfg.p_synonym):
            feats.append("synonym")
            return self.uniform(syn)
        return canonical

    def _place_word(self, loc: str, feats: list[str], speaker: str) -> str:
        """The location word, sometimes with a sub-location ("top drawer", "cabinet under the sink")."""
        w = self.word(loc, feats)
        if self.chance(self.cfg.p_sublocation * 2 * self.style[speaker].descriptive):
            feats.append("sublocation")
            if self.chance(0.5):
                return f"{self.uniform(SUBLOC_BEFORE)} {w}"
            others = [o for o in self.inv.locations if o != loc]
            if others and self.chance(0.5):   # another place as landmark: "the drawer under the shelf"
                return f"{w} {self.uniform(LANDMARK_PREP)} the {self.uniform(others)}"
            return f"{w} {self.uniform(SUBLOC_AFTER)}"
        return w

    def locn(self, loc: str, feats: list[str], speaker: str = ELD) -> str:
        return "the " + self._place_word(loc, feats, speaker)

    def loc(self, loc: str, feats: list[str], speaker: str = ELD) -> str:
        """'in the drawer', 'inside my cupboard', 'at the back of the shelf' (the preposition fits the place)."""
        w = self._place_word(loc, feats, speaker)
        surface = loc in self.cfg.surface_locations or w.split()[0] in self.cfg.surface_locations
        det = self.pick(("the", "the", "the", "my", "that", "our") if speaker == ELD else ("the", "the", "that"))
        prep = self.pick(LOC_PREP_SURFACE if surface else LOC_PREP_CONTAINER)
        return f"{prep} {det} {w}"

    def np(self, type_: str | None, attr: str | None, feats: list[str], speaker: str, det: str | None = None) -> str:
        """Noun phrase for an object: 'the red cup', 'my big tea mug', 'the blue one' (+ colour repair for ELD)."""
        det = det or self.pick(("the", "the", "the", "my", "that") if speaker == ELD else ("the", "the", "a"))
        head = self.word(type_, feats) if type_ else "one"
        style = self.style[speaker]
        pre = ""
        if type_ and self.chance(self.cfg.p_descriptor * 2 * style.descriptive):
            feats.append("descriptor")
            pre = self.uniform(SIZES) + " " if self.chance(0.5) else ""
            head = f"{self.uniform(USES.get(type_, SIZES))} {head}" if not pre or self.chance(0.3) else head
        if attr is None:
            return f"{det} {pre}{head}"
        if speaker == ELD and self.chance(self.cfg.p_repair):
            wrong = self.uniform([a for a in self.inv.attributes if a != attr])
            feats.append("repair")
            return f"{det} {wrong}- {det} {pre}{attr} {head}"
        return f"{det} {pre}{attr} {head}"

    def landmark(self, type_: str, feats: list[str]) -> str:
        """' next to the plates': another inventory type or a thing outside the inventory."""
        feats.append("landmark")
        others = [t for t in self.inv.types if t != type_]
        if others and self.chance(0.7):   # an inventory object as landmark: "next to the (green) bottle"
            colour = self.uniform(self.inv.attributes) + " " if self.chance(0.6) else ""
            thing = f"the {colour}{self.uniform(others)}"
        else:
            thing = self.uniform(THINGS)
        return f" {self.uniform(LANDMARK_PREP)} {thing}"

    def fill(self, template: str) -> str:
        """Fill the free slots of narrative grammars ({who}, {when}, {activity}, {thing})."""
        values = {"who": lambda: self.uniform(PEOPLE), "when": lambda: self.uniform(WHEN),
                  "activity": lambda: expand(self.uniform(ACTIVITY), self.rng), "thing": lambda: self.uniform(THINGS),
                  "food": lambda: self.uniform(FOODS), "place": lambda: self.uniform(PLACES)}
        for key, value in values.items():
            while "{" + key + "}" in template:
                template = template.replace("{" + key + "}", value(), 1)
        return template

    def _paraphrase(self, words: list[str], style: Idiolect) -> list[str]:
        """Word-level variation: a speaker's verbs and hedges ("get" -> "fetch", "think" -> "reckon") and an
        adverb after a pronoun or copula ("could you just get", "it's probably in") by her verbosity."""
        out = [self.uniform(LEXICON[w]) if w in LEXICON and self.chance(0.4) else w for w in words]
        slots = [i for i, w in enumerate(out[:-1]) if w.lower() in ADVERB_AFTER]
        if len(out) >= 4 and slots and self.chance(0.2 + 0.6 * style.verbosity):
            i = self.uniform(slots)
            out.insert(i + 1, self.uniform(ADVERB_AFTER[out[i].lower()]))
        return out

    def finish(self, text: str, feats: list[str], speaker: str, effort: float = 1.0) -> str:
        """Add a filler or a disfluency (repetition, false start), more often where `effort` is high.

        `effort` is above 1 at memory retrieval (guessing a place, narrative)
        and corrections, below 1 for routine moves, so disfluency clusters where
        people search for words.
        """
        style = self.style[speaker]
        rate = effort * style.disfluency
        words = text.replace(" ,", ",").split()
        words = self._paraphrase(words, style)
        if len(words) > 1 and words[0].lower() not in MARKERS and self.chance(style.marker_rate):
            words.insert(0, self.uniform(style.markers) + ("," if self.chance(0.3) else ""))
        if len(words) > 1 and self.chance(style.address_rate):   # addressing the other by name
            name = self.style[HEL if speaker == ELD else ELD].name
            words[-1] = words[-1].rstrip("?.,") + f", {name}" + ("?" if words[-1].endswith("?") else "")
        if len(words) > 1 and self.chance(min(0.9, self.cfg.p_filler * rate)):
            feats.append("filler")
            dets = [i for i, w in enumerate(words) if i > 0 and w in ("the", "a", "my", "that")]
            filler = self.uniform(style.fillers)
            if dets and self.chance(0.4):   # hesitation before the noun phrase: "the uh red cup" / "uh the"
                words.insert(self.uniform(dets), self.uniform(("uh", "um", "er")))
            else:
                words.insert(0, filler + ("," if self.chance(0.3) else ""))
        elif len(words) > 2 and self.chance(min(0.9, self.cfg.p_disfluency * rate)):
            i = int(self.rng.integers(0, len(words) - 1))
            if self.chance(0.5) and words[i].isalpha():
                feats.append("repetition")
                words.insert(i, words[i])
            elif words[0] in ("can", "could", "would"):   # "could you- can you get me..."
                feats.append("false_start")
                words.insert(0, self.uniform([m for m in ("can", "could", "would") if m != words[0]]) + " you-")
            elif words[0].isalpha():                       # "get- get me the cup", "where- where is it"
                feats.append("false_start")
                words.insert(0, words[0][:max(1, len(words[0]) - int(self.rng.integers(0, 3)))] + "-")
        return " ".join(words)


def _phrase(talk: _Talk, bank: Sequence[Phrase], answering: bool = False) -> tuple[str, str]:
    """Pick a phrase; a form with two acts is the first as an initiative, the second as an answer."""
    template, da = talk.pick(bank)
    template = expand(template, talk.rng)
    if isinstance(da, str):
        return template, da
    return template, da[1] if answering else da[0]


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
    return _with_object(refs, inv)


def _with_object(refs: Mapping[str, str], inv: Inventory) -> dict[str, str]:
    """`refs` in REF_KEYS order, with `object` whenever type and colour are both given."""
    out = {k: v for k, v in refs.items() if k != "object"}
    if "type" in out and "color" in out:
        out["object"] = inv.object_id(out["color"], out["type"])
    return {k: out[k] for k in REF_KEYS if k in out}


#: Words that refer to an object or a place without naming it (anaphora, deixis, "the red one").
REFERRING_WORDS = DEICTIC_WORDS | {"it", "one", "them"}
PLACE_WORDS = frozenset({"there", "here"})


def intended_referents(text: str, meant: Mapping[str, str], anaphor: Mapping[str, str],
                       explicit: Mapping[str, str], inv: Inventory) -> dict[str, str]:
    """The intent level of one utterance (module docstring): the explicit referents, plus the
    meant type/colour the words leave open when they refer to an object (a referring word, or the
    other of type/colour named), the meant location when they say there/here, and what a
    referring word refers to in the dialogue (`anaphor`)."""
    words = set(_words(text))
    refers = bool(REFERRING_WORDS & words)
    intent = dict(explicit)
    for key, value in meant.items():
        other = {"type": "color", "color": "type"}.get(key)
        if key not in intent and ((other is not None and (refers or other in explicit))
                                  or (key == "location" and PLACE_WORDS & words)):
            intent[key] = value
    if refers:
        for key, value in anaphor.items():
            intent.setdefault(key, value)
    return _with_object(intent, inv)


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
    misheard: tuple[str, str] | None = None   # (slot, value HEL heard instead of what ELD said)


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
        self.confirming: tuple[str, str] = ("", "")   # (slot, value) of HEL's pending confirmation
        self.done = self.success = self.misunderstanding = False
        self.wrong_guesses = 0
        self.opening = "neither"

    # -- helpers ---------------------------------------------------------------------------------

    def _say(self, speaker: str, template: str, da: str | None = None, refs: Mapping[str, str] | None = None,
             feats: list[str] | None = None, point: str | None = None, ho: tuple[str, str] | None = None,
             action: str | None = None, effort: float = ROUTINE, overlap: bool = False,
             anaphor: Mapping[str, str] | None = None, **fill: Any) -> _Act:
        """Append one move; `refs` are the meant referents, the act keeps the annotated ones (and
        the intent level, with `anaphor`: what a referring word of the move refers to in context).

        Fill values may be callables, evaluated only when the template uses them.
        `effort` scales disfluency (`_Talk.finish`); `overlap` starts the move
        during the previous utterance (a backchannel).
        """
        feats = [] if feats is None else feats
        template = self.t.fill(template)
        values = {k: (v() if callable(v) else v) for k, v in fill.items() if "{" + k + "}" in template}
        text = self.t.finish(template.format(**values), feats, speaker, effort) if template else None
        gold = annotate_referents(text, refs or {}, point, ho[1] if ho else None, self.inv) if text else {}
        intent = intended_referents(text, refs or {}, anaphor or {}, gold, self.inv) if text else {}
        act = _Act(speaker, text, da if text else None, gold, point, ho,
                   ACTION_ID[action] if action else None, tuple(sorted(set(feats))), overlap, intent)
        self.acts.append(act)
        return act

    def _last(self, speaker: str | None = None) -> _Act | None:
        """The latest utterance (of `speaker`, if given) in this task."""
        return next((a for a in reversed(self.acts) if a.text and speaker in (None, a.speaker)), None)

    def _answering(self, kinds: tuple[str, ...] = QUESTIONS) -> bool:
        """Whether the latest utterance is the other speaker's question (of one of `kinds`)."""
        last = self._last()
        return last is not None and last.da in kinds

    def _backchannel(self, act: _Act) -> None:
        """HEL's "mhm" during a long ELD turn, overlapping it (an acknowledge)."""
        if act.text and len(act.text.split()) > 10 and self.t.chance(self.cfg.p_backchannel):
            self._say(HEL, self.t.pick(HEL_BACKCHANNEL), "acknowledge", action="acknowledge", overlap=True)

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
        return self.t.uniform(wrong)

    def _mishear(self, refs: Mapping[str, str]) -> dict[str, str]:
        """What HEL takes in: with p_mishear one slot becomes another inventory value."""
        heard = dict(refs)
        keys = [k for k in ("type", "color", "location") if k in heard]
        if not keys or not self.t.chance(self.cfg.p_mishear):
            return heard
        key = self.t.uniform(keys)
        pool = {"type": self.inv.types, "color": self.inv.attributes, "location": self.inv.locations}[key]
        others = [v for v in pool if v != heard[key]]
        w = np.array([confusability(heard[key], v) for v in others])
        heard[key] = others[int(self.t.rng.choice(len(others), p=w / w.sum()))]
        return heard

    def _hear(self, refs: Mapping[str, str], point: str | None = None, exact: bool = False) -> None:
        """Update HEL's hypotheses from an ELD move (speech possibly misheard unless `exact`, pointing seen)."""
        heard = dict(refs) if exact else self._mishear(refs)
        shown = _target_slots(point, self.inv)
        if all(refs.get(k, v) == v for k, v in shown.items()):   # words that contradict the gesture win
            heard.update(shown)
        h = self.h
        for key in ("type", "color"):
            if key in heard:
                h.misheard = (key, heard[key]) if heard[key] != refs.get(key, heard[key]) else (
                    None if h.misheard is not None and h.misheard[0] == key else h.misheard)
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
            if t.chance(cfg.p_landmark):
                np_text += t.landmark(self.type, feats)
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
        if t.chance(t.style[ELD].polite * 0.5):
            text += " " + t.pick(ELD_POLITE)
        text, effort = self._elaborate(text, feats, refs.get("location"))
        if t.chance(cfg.p_abandon):
            feats.append("abandoned")
            text = f"{t.pick(ELD_ABANDON)}- {t.pick(ELD_ABANDON_LINK)}, {text}"
        act = self._say(ELD, "{x}", da, refs, feats, point=point, effort=effort, x=text)
        self._hear(act.refs, point)
        self._backchannel(act)

    def _elaborate(self, text: str, feats: list[str], loc: str | None) -> tuple[str, float]:
        """ELD's multi-clause turn: a reason and/or a narrative clause (by her verbosity), and its effort.

        A narrative names `loc` (the place ELD already states) or no place at all.
        """
        t = self.t
        verbose = 2 * self.cfg.p_narrative * t.style[ELD].verbosity
        effort = RETRIEVAL if not self.knows else ROUTINE
        if t.chance(verbose):
            feats.append("reason")
            text += t.uniform((", ", " because ", ", you see, ", " since ", ". ")) + t.fill(t.pick(REASONS))
        if t.chance(verbose):
            feats.append("narrative")
            if loc is None:
                clause = t.fill(t.pick(NARRATIVE_NO_LOC))
            else:
                clause = t.fill(t.pick(NARRATIVE)).format(loc=t.loc(loc, feats))
            text += t.uniform((", ", " and ", ", I think ", ". ", ", well, ")) + clause
            effort = RETRIEVAL
        return text, effort

    # -- HEL -------------------------------------------------------------------------------------

    def _hel_step(self) -> None:
        h, t = self.h, self.t
        last = self._last()
        if (self.pending in ("request", "answer") and last is not None and last.speaker == ELD and last.refs
                and t.chance(self.cfg.p_hear_repair * (2.0 if len(last.text.split()) > 8 else 1.0))):
            return self._hear_repair(last)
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
            return self._open(t.uniform(unsearched))
        if not h.verified_loc and (h.loc_hyp in h.searched or t.chance(self.cfg.p_verify_location)):
            return self._verify_location()   # a place searched before is never reopened without asking
        if h.type_hyp and not h.verified_type and t.chance(self.cfg.p_verify_type):
            return self._verify_type()
        if self.pending in ("request", "answer") and t.chance(self.cfg.p_hel_ack * 0.5):
            self._acknowledge()
        self._open(h.loc_hyp)

    def _hear_repair(self, last: _Act) -> None:
        """Other-initiated repair: HEL asks again ("sorry, where?"), ELD repeats the key words, HEL hears them."""
        t = self.t
        refs = {k: v for k, v in last.refs.items() if k != "object"}
        loc_only = "location" in refs and not {"type", "color"} & set(refs)
        bank, action = (HEL_REPAIR_LOC, "ask_location") if loc_only else (HEL_REPAIR_OBJ, "ask_object")
        self._say(HEL, t.pick(bank), "query-w", {}, ["hearing_repair"], action=action)
        feats: list[str] = ["repeat"]
        parts = []
        if not loc_only:
            parts.append(t.np(refs.get("type"), refs.get("color"), feats, ELD, det="the"))
        if "location" in refs:
            parts.append(t.loc(refs["location"], feats))
        act = self._say(ELD, t.pick(ELD_REPEAT), "reply-w", refs, feats, x=" ".join(parts))
        self._hear(act.refs, exact=True)
        self.pending = "answer"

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
        eld = self._last(ELD)
        template, da = _phrase(self.t, HEL_VERIFY_LOC, answering=eld is not None and eld.point is not None)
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
            last = self._last()
            template, da = _phrase(t, HEL_OPEN_TALK, answering=last is not None and last.speaker == ELD)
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
        if not cands and h.misheard is not None and self.cfg.p_confirm > 0 and t.chance(self.cfg.p_confirm):
            return self._confirm()
        if not cands:
            return self._not_here()
        if h.attr_hyp is None and len(cands) > 1 and not t.chance(self.cfg.p_hel_guess_colour):
            return self._ask_attr()
        self._show(t.uniform(cands))

    def _show(self, obj: str) -> None:
        """verify_object: take the object out and show it ('this one?'), at most one H-O per utterance."""
        t, h = self.t, self.h
        attr, type_ = self.inv.split_object(obj)  # type: ignore[misc]
        feats: list[str] = []
        named = t.chance(0.3)
        template, da_options = t.pick(HEL_SHOW_NAMED if named else HEL_SHOW_PLAIN)
        template = expand(template, t.rng)
        if isinstance(da_options, str):
            da = da_options
        else:  # the same "this one?" is a check when HEL is confident about the object, a query-yn when not
            da = "check" if h.attr_hyp is not None else "query-yn"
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

    def _confirm(self) -> None:
        """After a failed search for a misheard value, HEL asks about the value most easily taken for
        the one it heard (drawn by `confusability`, as the mishearing was), instead of giving up on the place."""
        t, h = self.t, self.h
        key, heard = h.misheard  # type: ignore[misc]
        pool = self.inv.types if key == "type" else self.inv.attributes
        others = [v for v in pool if v != heard]
        w = np.array([confusability(heard, v) for v in others])
        alt = others[int(t.rng.choice(len(others), p=w / w.sum()))]
        type_, attr = (alt, None) if key == "type" else (h.type_hyp, alt)
        heard_type, heard_attr = (heard, None) if key == "type" else (h.type_hyp, heard)
        feats: list[str] = ["confirm"]
        template, da = _phrase(t, HEL_CONFIRM)
        self._say(HEL, template, da, _slots(type_, attr), feats, action="verify_type",
                  alt=lambda: t.np(type_, attr, feats, HEL, det="the"),
                  heard=lambda: t.np(heard_type, heard_attr, feats, HEL, det="the"))
        h.misheard = None
        self.pending = "confirm"
        self.confirming = (key, alt)

    def _not_here(self) -> None:
        t, h = self.t, self.h
        loc = h.open_loc
        feats: list[str] = []
        template, da = _phrase(t, HEL_NOT_HERE, answering=self._answering(("query-yn",)))
        refs = _slots(h.type_hyp if "{type}" in template else None, loc=loc if "{loc}" in template else None)
        fill = dict(type=self._word(h.type_hyp, feats), loc=lambda: t.loc(loc, feats))
        sought = _slots(h.type_hyp, h.attr_hyp, loc)   # "it's not in here": the thing HEL looks for, the place
        after_put_back = bool(self.acts) and self.acts[-1].ho is not None and self.acts[-1].ho[0] == "put-back"
        if t.chance(0.4) and not after_put_back:   # (a close right after a put-back would belong to it)
            self._say(HEL, template, da, refs, feats, ho=("close", loc), action="acknowledge", anaphor=sought, **fill)
        else:
            self._say(HEL, template, da, refs, feats, action="acknowledge", anaphor=sought, **fill)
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
        last = self._last(ELD)
        template, da = _phrase(t, HEL_HANDOVER, answering=last is not None and last.da == "reply-y")
        type_ = self.inv.split_object(h.obj)[1]  # type: ignore[index]
        refs = _slots(type_) if "{type}" in template else {}
        self._say(HEL, template, da, refs, feats, ho=("hand-over", h.obj), action="hand_over",
                  type=self._word(type_, feats))
        self.success = h.obj == self.target
        handed = _target_slots(h.obj, self.inv)   # "thanks, that's the one"
        h.obj = None
        if t.chance(0.85):
            self._say(ELD, t.pick(ELD_THANKS), "acknowledge", anaphor=handed)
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
            "confirm": self._answer_confirm,
            "verify_location": self._answer_verify_location, "opened": self._react_opened,
            "not_here": self._react_not_here, "showing": self._react_shown,
        }.get(self.pending, self._react_quiet)
        last = self._last(HEL)
        if (self.pending in ("ask_object", "ask_attr", "ask_location", "verify_type", "verify_location")
                and last is not None and last is self._last() and self.t.chance(self.cfg.p_eld_repair)):
            self._eld_repair(last)
        handler()

    def _eld_repair(self, question: _Act) -> None:
        """ELD did not catch HEL's question ("pardon?", a query-w); HEL says it again, with its gesture."""
        t = self.t
        self._say(ELD, t.pick(REPAIR_OPEN), "query-w", {}, ["hearing_repair"])
        text = t.uniform(("{x}", "I said {x}", "{x}", "sorry, {x}")).format(x=question.text)
        self._say(HEL, "{x}", question.da, question.refs, ["repeat"], point=question.point,
                  action=ACTION_NAMES[question.hel_action] if question.hel_action is not None else None, x=text)

    def _answer(self, text: str, da: str, refs: dict[str, str], feats: list[str], point: str | None = None,
                effort: float = ROUTINE) -> None:
        act = self._say(ELD, "{x}", da, refs, feats, point=point, effort=effort, x=text)
        self._hear(act.refs, point)
        self.pending = "answer"
        self._backchannel(act)

    def _point_at_goal(self, da: str) -> None:
        """Deixis: 'that one' while pointing at the goal object; or the colour in words while the
        pointing lands on a neighbour of another colour (imprecise pointing: the words win)."""
        self.told_type = self.told_attr = True
        neighbours = [o for o in self.scene[self.location]
                      if o != self.target and self.inv.split_object(o)[0] != self.attr]  # type: ignore[index]
        if neighbours and self.t.chance(self.cfg.p_point_slip):
            feats = ["deixis", "imprecise_point"]
            text = self.t.pick(ELD_NAMED_DEIXIS).format(one=self._one(feats))
            return self._answer(text, da, _slots(self.type, self.attr), feats, point=self.t.uniform(neighbours))
        self._answer(self.t.pick(ELD_DEICTIC_OBJ), da, _slots(self.type, self.attr), ["deixis"],
                     point=self.target)

    def _answer_object(self) -> None:
        t = self.t
        if self._visible_goal() and t.chance(self.cfg.p_eld_point):
            return self._point_at_goal("reply-w")
        feats: list[str] = []
        np_text, refs = self._goal_np(feats)
        if t.chance(self.cfg.p_landmark):
            np_text += t.landmark(self.type, feats)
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
        others = [a for a, ty in (self.inv.split_object(o) for o in self.scene[self.location])  # type: ignore[misc]
                  if ty == self.type and a != self.attr]
        if others and t.chance(0.3):   # ruling out the distractor: "the red one, not the blue one"
            feats.append("negated")
            text += f", not the {t.uniform(others)} one"
        self._answer(text, "reply-w", _slots(self.type, self.attr), feats)

    def _answer_location(self) -> None:
        t = self.t
        if not self.knows and self.stated_loc is None and not self.dont_know and t.chance(self.cfg.p_dont_know):
            template, da = _phrase(t, ELD_DONT_KNOW, answering=True)
            self._say(ELD, self._self_talk(template), da, effort=RETRIEVAL)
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
        effort = ROUTINE
        if t.chance(self.cfg.p_landmark):   # "in the drawer, under the blue plate"
            text += "," + t.landmark(self.type, feats)
        if not self.knows:
            text, effort = self._self_talk(text), RETRIEVAL
        if t.chance(self.cfg.p_narrative * t.style[ELD].verbosity):
            feats.append("narrative")
            text += t.uniform((", ", " and ", ", I think ", ". ")) + t.fill(t.pick(NARRATIVE)).format(
                loc=t.loc(loc, feats))
            effort = RETRIEVAL
        self._answer(text, "reply-w", _slots(loc=loc), feats, point=loc if t.chance(0.15) else None, effort=effort)

    def _self_talk(self, text: str) -> str:
        """A guessing ELD thinks aloud first ("now where did I put it, maybe in the drawer")."""
        if self.t.chance(self.cfg.p_self_talk * 2 * self.t.style[ELD].verbosity):
            return f"{self.t.pick(ELD_SELF_TALK)}, {text}"
        return text

    def _correct(self, x_text: str, refs: dict[str, str], feats: list[str],
                 anaphor: Mapping[str, str] | None = None) -> None:
        """ELD rejects and corrects: 'no, the red one' in one go, or 'no' then a clarification;
        `anaphor` is what HEL offered ("not that one" refers to it)."""
        t = self.t
        if t.chance(0.4):
            self._say(ELD, t.pick(ELD_NO), "reply-n", anaphor=anaphor)
            act = self._say(ELD, t.pick(ELD_CLARIFY_X), "clarify", refs, feats, effort=CORRECTION, x=x_text)
        else:   # a multifunctional "no, the blue one" answers first: reply-n (docs/ANNOTATION.md)
            act = self._say(ELD, t.pick(ELD_NO_CORRECT), "reply-n", refs, feats, effort=CORRECTION,
                            anaphor=anaphor, x=x_text)
        self._hear(act.refs)

    def _answer_verify_type(self) -> None:
        t, h = self.t, self.h
        offered = _slots(h.type_hyp, h.attr_hyp)   # "a cup?": what "yes, that's it" refers to
        if h.type_hyp == self.type and h.attr_hyp in (None, self.attr):
            self._say(ELD, t.pick(ELD_YES), "reply-y", anaphor=offered)
        else:
            self.misunderstanding = True
            feats: list[str] = []
            np_text, refs = self._goal_np(feats, with_attr=h.attr_hyp is not None or t.chance(0.5))
            h.type_hyp = h.attr_hyp = None
            self._correct(np_text, refs, feats, anaphor=offered)
        self.pending = "answer"

    def _answer_confirm(self) -> None:
        """ELD answers HEL's confirmation: "yes" when it asked about what she said, else "no, the red
        one"; HEL hears the answer exactly (a confirmation does not chain another mishearing)."""
        t, h = self.t, self.h
        key, alt = self.confirming
        said = self.type if key == "type" else self.attr
        feats: list[str] = []
        x = t.np(self.type if key == "type" else None, said if key == "color" else None, feats, ELD, det="the")
        refs = _slots(self.type, said if key == "color" else None)
        if alt == said:
            act = self._say(ELD, t.pick(ELD_CONFIRM_YES), "reply-y", refs, feats, anaphor=refs, x=x)
        else:
            act = self._say(ELD, t.pick(ELD_CONFIRM_NO), "reply-n", refs, feats, effort=CORRECTION, x=x)
        if key == "type":
            h.type_hyp = said
        else:
            h.attr_hyp = said
        self._hear(act.refs, exact=True)
        self.pending = "answer"

    def _answer_verify_location(self) -> None:
        t, h = self.t, self.h
        if self.belief is None:
            self.belief = self._guess()
        offered = _slots(loc=h.loc_hyp)   # the place HEL points at: "yes, in there" / "no, not there"
        if h.loc_hyp == self.belief:
            self._tell_location(self.belief)
            self._say(ELD, t.pick(ELD_YES_LOC), "reply-y", anaphor=offered)
        else:
            self.misunderstanding = self.misunderstanding or self.stated_loc is not None
            self._tell_location(self.belief)
            h.loc_hyp = None
            if t.chance(0.3):
                self._say(ELD, t.pick(ELD_NO_LOC), "reply-n", anaphor=offered)
            else:
                feats: list[str] = []
                self._correct(t.loc(self.belief, feats), _slots(loc=self.belief), feats, anaphor=offered)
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
                self._point_at_goal("clarify" if self.told_type else "instruct")   # given vs new information
        elif t.chance(self.cfg.p_eld_query):
            self._eld_query()
        elif self.told_type and not self.told_attr and t.chance(0.3):
            feats: list[str] = []
            self._answer(t.pick(ELD_CLARIFY_ATTR).format(one=self._one(feats), attr=self.attr), "clarify",
                         _slots(self.type, self.attr), feats)
        elif t.chance(self.cfg.p_off_task * 2 * t.style[ELD].verbosity):
            self._off_task()
        else:
            if t.chance(0.25):
                self._say(ELD, t.pick(ELD_ACK), "acknowledge")
            self.pending = "quiet"

    def _off_task(self) -> None:
        """A short off-task remark while HEL searches (an explain), and HEL's receipt (an acknowledge)."""
        t = self.t
        self._say(ELD, t.fill(t.pick(OFF_TASK)), "explain", {}, ["off_task"])
        if t.chance(0.8):
            self._say(HEL, t.pick(HEL_OFF_TASK_REPLY), "acknowledge", action="acknowledge")
        self.pending = "quiet"

    def _reject_opened(self, opened: str) -> None:
        """HEL opened another place than ELD said: 'no, not there' + the place; HEL closes it again."""
        t, h = self.t, self.h
        self.misunderstanding = True
        self._say(ELD, t.pick(ELD_NO_LOC), "reply-n", anaphor=_slots(loc=opened))
        if t.chance(0.4):   # a negated constraint: "it's in the drawer, not in the cabinet"
            loc, feats = self.stated_loc, ["negated"]
            self._tell_location(loc)
            act = self._say(ELD, t.pick(ELD_NOT_THERE), "clarify", _slots(loc=loc), feats, effort=CORRECTION,
                            loc=lambda: t.loc(loc, feats), wrong=lambda: t.loc(opened, feats))
            self._hear(act.refs)
            self.pending = "answer"
        else:
            self._tell(ELD_TELL_LOC, self.stated_loc, clarify=True)
        self._close(opened)
        h.open_loc = None
        if h.loc_hyp == opened:
            h.loc_hyp = None

    def _tell(self, bank: Sequence[Phrase], loc: str, clarify: bool = False, point: str | None = None) -> None:
        t = self.t
        feats: list[str] = ["deixis"] if point else []
        template, da = _phrase(t, bank)
        if clarify and da == "explain":   # restating the place after a rejection clarifies it
            da = "clarify"
        self._tell_location(loc)
        act = self._say(ELD, template, da, _slots(loc=loc), feats, point=point, loc=lambda: t.loc(loc, feats),
                        locn=lambda: t.locn(loc, feats))
        self._hear(act.refs, point)
        self.pending = "answer"

    def _eld_query(self) -> None:
        """ELD asks while HEL searches; HEL answers without acting."""
        t, h = self.t, self.h
        here = _slots(loc=h.open_loc)   # "is it in there?", "do you see it?": the place HEL searches
        if t.chance(0.7):
            self._say(ELD, t.pick(ELD_QUERY_YN), "query-yn", anaphor=here)
            found = h.type_hyp is not None and bool(self._candidates())
            self._say(HEL, t.pick(HEL_YES if found else HEL_NOT_YET), "reply-y" if found else "reply-n",
                      action="acknowledge")
        else:
            self._say(ELD, t.pick(ELD_QUERY_W), "query-w", anaphor=here)
            inside = self.scene[h.open_loc]
            if not inside:
                self._say(HEL, t.pick(("nothing", "it's empty", "nothing at all")), "reply-w", action="acknowledge")
            else:
                attr, type_ = self.inv.split_object(t.uniform(inside))  # type: ignore[misc]
                feats: list[str] = []
                where = t.landmark(type_, feats) if t.chance(self.cfg.p_landmark) else ""
                self._say(HEL, t.pick(HEL_DESCRIBE), "reply-w", _slots(type_, attr), feats,
                          action="acknowledge", a_np=lambda: t.np(type_, attr, feats, HEL, det="a") + where)
        self.pending = "quiet"

    def _react_not_here(self) -> None:
        t = self.t
        loc = self.h.searched[-1]
        if loc == self.location:     # it is there: HEL got the object wrong
            self.misunderstanding = True
            feats: list[str] = []
            given = self.told_type and self.told_attr
            np_text, refs = self._goal_np(feats, with_attr=True)
            point = loc if t.chance(self.cfg.p_eld_point) else None
            if point:
                feats.append("deixis")
            template = t.pick(("but it's there, {np}", "it is in there, {np}", "it should be there, {np}",
                               "look again, {np}", "it's there, {np}"))
            da = "clarify" if given else "explain"   # restating the goal clarifies; naming it anew explains
            act = self._say(ELD, template, da, {**refs, "location": loc}, feats, point=point, effort=CORRECTION,
                            np=np_text)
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
            template, da = _phrase(t, ELD_DONT_KNOW)
            self._say(ELD, self._self_talk(template), da, effort=RETRIEVAL)
            self.stated_loc = self.belief = None
            self.dont_know = True
            self.pending = "answer"
            return
        new = self._guess()
        self._tell(ELD_REGUESS, new, point=new if t.chance(self.cfg.p_eld_point * 0.5) else None)

    def _react_shown(self) -> None:
        t, h = self.t, self.h
        shown = _target_slots(h.obj, self.inv)   # what "that (one)" / "it" refers to
        if h.obj == self.target:
            self.verdict = "yes"
            self.pending = "answer"
            if not t.chance(0.07):
                self._say(ELD, t.pick(ELD_YES), "reply-y", anaphor=shown)
                return
            feats: list[str] = []   # ELD double-checks before accepting
            template = t.pick(ELD_CHECK)
            self._say(ELD, template, "check", _slots(self.type, self.attr), feats, anaphor=shown,
                      np=lambda: t.np(self.type, self.attr, feats, ELD, "the"),
                      one=lambda: t.np(None, self.attr, feats, ELD, "the"), attr=self.attr)
            self._say(HEL, t.pick(HEL_YES), "reply-y", action="acknowledge")
            self._say(ELD, t.pick(SHORT_YES), "acknowledge")   # receipt of HEL's answer
            return
        self.misunderstanding = True
        self.verdict = "no"
        if t.chance(self.cfg.p_give_up_repair):
            return self._give_up()
        shown_type = self.inv.split_object(h.obj)[1]  # type: ignore[index]
        feats = []
        self.pending = "answer"
        if self._visible_goal() and t.chance(self.cfg.p_eld_point):
            self._say(ELD, t.pick(ELD_NO), "reply-n", anaphor=shown)
            if t.chance(0.3):
                self._say(ELD, t.pick(ELD_CLARIFY_OTHER), "clarify", {}, ["deixis"], point=self.target)
                self._hear({}, self.target)
            else:
                self._point_at_goal("clarify")
        elif shown_type != self.type:
            np_text, refs = self._goal_np(feats, with_attr=t.chance(0.5))
            h.type_hyp = h.attr_hyp = None
            self._correct(np_text, refs, feats, anaphor=shown)
        elif t.chance(0.2):
            self._say(ELD, t.pick(ELD_NO), "reply-n", anaphor=shown)
            h.attr_hyp = None
        else:
            one = self._one(feats)
            if t.chance(0.6):   # a negated constraint: "the blue one, not the red one"
                feats.append("negated")
                one += f", not the {self.inv.split_object(h.obj)[0]} one"  # type: ignore[index]
            self._correct(one, _slots(self.type, self.attr), feats, anaphor=shown)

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
                                _slots(self.type, self.attr), feats)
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
        if act.overlap:   # a backchannel inside the other speaker's ongoing utterance
            begin = self.last_start + _ms(self._u(0.3, 0.7) * (self.cursor - self.last_start) / 1000)
        begin = max(begin, self.last_end[act.speaker] + 150, self.last_start + 150)
        spans = {k: (begin + s + shift, begin + e + shift) for k, (s, e) in comps.items()}
        end = begin + span
        self.prev_tail = "utt" not in spans or end > spans["utt"][1]
        self.prev_speaker, self.last_start = act.speaker, begin
        self.last_end[act.speaker] = end
        self.cursor = max(self.cursor, end)
        return Move(speaker=act.speaker, start_ms=begin, end_ms=end, text=act.text, da=act.da, da_clean=act.da,
                    refs=act.refs, intent=act.intent, point=act.point, ho_action=act.ho[0] if act.ho else None,
                    ho_target=act.ho[1] if act.ho else None, utt_span=spans.get("utt"),
                    point_span=spans.get("point"), ho_span=spans.get("ho"), hel_action=act.hel_action,
                    features=act.features)


def _annotation_noise(rng: np.random.Generator, move: Move, rate: float, tags: Sequence[str]) -> Move:
    """With `rate` x difficulty, the annotated label becomes a plausible neighbour of the intended one.

    Short forms (at most 2 words: "okay", "the red one") and long multi-clause
    turns are hard to label (x1.4), the rest easier (x0.75); the mean stays near `rate`.
    """
    if move.da is None:
        return move
    n_words = len(move.text.split()) if move.text else 0
    if rng.random() >= rate * (1.4 if n_words <= 2 or n_words > 10 else 0.75):
        return move
    options = [d for d in DA_NEIGHBOURS.get(move.da, ()) if d in tags]
    if not options:
        return move
    return replace(move, da=options[int(rng.integers(len(options)))])


#: What a recogniser may write for a word: homophones and near-homophones of the scene words and
#: of short words whose loss changes the meaning.
ASR_CONFUSIONS: dict[str, tuple[str, ...]] = {
    "red": ("read", "bread", "bed"), "drawer": ("draw", "door", "drawing"), "blue": ("blew", "glue"),
    "cup": ("cop", "cap", "up"), "mug": ("mud", "hug", "much"), "ball": ("bowl", "bull", "all"),
    "bottle": ("battle", "model"), "plate": ("play", "plait", "late"), "dish": ("this", "fish"),
    "spoon": ("soon", "spoons"), "shelf": ("self", "shell"), "rack": ("rock", "back"),
    "cabinet": ("cabin", "cabinets"), "cupboard": ("cover", "covered"), "green": ("clean", "cream", "queen"),
    "yellow": ("hello", "mellow"), "white": ("right", "quite", "wide"), "flask": ("flat", "ask"),
    "there": ("their", "the"), "one": ("won", "on"), "where": ("were", "wear"), "no": ("know", "now"),
    "here": ("hear", "year"), "not": ("knot", "now"),
}
_FILLER_TOKENS = frozenset({"uh", "um", "er", "uh,", "um,", "er,"})


def _recognise(rng: np.random.Generator, move: Move, cfg: SynthConfig) -> Move:
    """The recogniser's output for an utterance (the `text` tier); the transcript goes to `text_clean`.

    Fillers and cut-off fragments are dropped with `p_asr_minor` each; with
    `p_asr_error` the utterance gets one serious error: a confusable word
    ("red" -> "read", "drawer" -> "draw") is substituted, or, when none
    occurs, a word is deleted.
    """
    if move.text is None:
        return move
    words = [w for w in move.text.split()
             if not ((w.lower() in _FILLER_TOKENS or w.endswith("-")) and rng.random() < cfg.p_asr_minor)]
    if rng.random() < cfg.p_asr_error and len(words) > 0:
        bare = [re.sub(r"[^a-z']", "", w.lower()) for w in words]
        confusable = [i for i, w in enumerate(bare) if w in ASR_CONFUSIONS]
        if confusable:
            i = confusable[int(rng.integers(len(confusable)))]
            options = ASR_CONFUSIONS[bare[i]]
            words[i] = words[i].lower().replace(bare[i], options[int(rng.integers(len(options)))])
        elif len(words) > 1:
            del words[int(rng.integers(len(words)))]
    text = " ".join(words) or move.text
    return replace(move, text=text, text_clean=move.text)


def confusability(heard: str, other: str) -> float:
    """How easily `heard` is taken for `other`: string similarity of the words, plus a floor."""
    return 0.05 + SequenceMatcher(None, heard, other).ratio()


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
    rng_dialogue, rng_time, rng_noise, rng_asr = (np.random.default_rng(s) for s in seq.spawn(4))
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
        moves = [_recognise(rng_asr, _annotation_noise(rng_noise, clock.place(a), cfg.da_noise, inv.da_tags), cfg)
                 for a in acts]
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
    "clean": LinguisticType("clean-transcript", time_alignable=False, constraint="Symbolic_Association"),
    "point": LinguisticType("pointing"),
    "ho": LinguisticType("haptic-ostensive"),
    "task": LinguisticType("task"),
}
AUTHOR = "corpus-tools synth (synthetic corpus)"


def clean_tier_name(tiers: TierNames, speaker: str) -> str:
    """The tier of the clean transcript: a child of the utterance tier named `<utt tier>-clean`."""
    return f"{tiers.name('utt', speaker)}-clean"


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
            Tier(clean_tier_name(tiers, speaker), lt["clean"].type_id,
                 tuple(RefAnnotation(i, m.text_clean or m.text) for i, m in enumerate(utts)),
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
                    c["asr_changed"] += m.text != m.text_clean
                    labels.setdefault((m.text_clean or m.text).lower(), set()).add(m.da_clean)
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
        "lexical": {k: ({a: r(x) for a, x in v.items()} if isinstance(v, dict) else r(v) if isinstance(v, float) else v)
                    for k, v in lexical_measures(utterance_frame([m.text for m in utts],
                                                                 [m.da for m in utts])).items()},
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
