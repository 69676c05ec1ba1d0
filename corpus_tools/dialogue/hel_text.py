"""Execution side of the sense-plan-act cycle: HEL's action -> an utterance (rule-based, several phrasings).

The seed's robot turned the IM's DA + physical action into speech with a rule-based
generator; this one does the same for MCAP records and the interactive console.
Phrasings are picked with the caller's random generator, so records stay seeded.
"""

from __future__ import annotations

import numpy as np

from corpus_tools.core.config import Inventory
from corpus_tools.core.spec import ACTION_NAMES
from corpus_tools.dialogue.belief import Hypotheses

#: Phrasings per HEL action; {type}, {location}, {object} are filled from HEL's hypotheses.
PHRASINGS: dict[str, tuple[str, ...]] = {
    "ask_object": ("What are you looking for?", "What can I get you?", "What do you need?",
                   "Which object do you want?", "Tell me what you'd like me to find."),
    "ask_location": ("Where is it?", "Where should I look?", "Where do you think it is?",
                     "Where did you leave it?", "Do you know where it is?"),
    "verify_type": ("A {type}, right?", "You want a {type}?", "So it's a {type}?",
                    "Did you say a {type}?", "The {type}, is that right?"),
    "verify_location": ("In the {location}?", "Is it in the {location}?", "This {location} here?",
                        "You mean the {location}?", "Over there, in the {location}?"),
    "search_location": ("Let me look in the {location}.", "I'll open the {location}.",
                        "Let me check the {location}.", "Okay, opening the {location}.",
                        "I'll have a look in the {location}."),
    "verify_object": ("Is it this one?", "This one?", "How about this {type}?", "Is this the one?",
                      "Is this it?"),
    "hand_over": ("Here you go.", "Here it is.", "Here you are.", "There you go.", "Here's your {type}."),
    "put_back": ("I'll put it back.", "Okay, putting this one back.", "Not this one then.",
                 "Let me put that back.", "Okay, back it goes."),
    "acknowledge": ("Okay.", "Alright.", "I see.", "Mm-hmm.", "Got it."),
}
_FALLBACK = {"type": "object", "location": "place", "object": "object"}


def hel_utterance(action: int, rng: np.random.Generator, *, type_: str | None = None,
                  location: str | None = None, obj: str | None = None) -> str:
    """One HEL utterance for `action`, with slot values from HEL's current hypotheses."""
    options = PHRASINGS[ACTION_NAMES[action]]
    template = options[int(rng.integers(len(options)))]
    return template.format(type=type_ or _FALLBACK["type"], location=location or _FALLBACK["location"],
                           object=obj or _FALLBACK["object"])


def hel_slots(action: int, hyp: Hypotheses, target: str | None, inventory: Inventory) -> dict[str, str | None]:
    """Slot values for HEL's utterance (`hel_utterance` keywords): its hypotheses, with the
    action's own target (the location it opens, the object it shows)."""
    location = target if target in inventory.locations else hyp.location
    obj = target if target is not None and inventory.split_object(target) else hyp.object
    type_ = hyp.type if hyp.type is not None or obj is None else inventory.split_object(obj)[1]
    return {"type_": type_, "location": location, "obj": obj}
