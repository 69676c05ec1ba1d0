"""Template sentences for ELD's clean intents (when no corpus utterance pool is used).

Every frame says every slot the intent carries, so a recording's `/eld/utterance`
never contradicts its `/eld/intent`.
"""

from __future__ import annotations

from corpus_tools.core.config import Inventory
from corpus_tools.core.spec import Intent


def _noun_phrase(intent: Intent) -> str | None:
    if intent.type is not None:
        return " ".join(["the"] + [w for w in (intent.attribute, intent.type) if w is not None])
    return f"the {intent.attribute} one" if intent.attribute is not None else None


#: Sentence frames per DA: (frame for a noun phrase as object, frame for a bare answer).
_FRAMES: dict[str, str] = {
    "instruct": "Get me {obj}.", "explain": "I'm looking for {obj}.", "query-yn": "Is that {obj}?",
    "query-w": "Where is {obj}?", "check": "{bare}?", "reply-w": "{bare}.", "clarify": "I mean {obj}.",
    "reply-y": "Yes{tail}.", "reply-n": "No{tail}.", "acknowledge": "Okay{tail}.", "ready": "Okay, ready{tail}.",
    "align": "Okay{tail}?",
}


def template_utterance(intent: Intent, inventory: Inventory) -> str | None:
    """A short sentence for a clean intent: its DA's frame filled with every slot it carries
    (pointing at an object -> "that one", at a location -> "there"), so the words say what the
    intent says; None for silence. Used when
    no corpus utterance pool is available."""
    if intent.da is None:
        return None
    at_location = intent.point_target in inventory.locations
    noun = _noun_phrase(intent) or ("that one" if intent.point_target is not None and not at_location else None)
    where = f"in the {intent.location}" if intent.location else ("there" if at_location else None)
    bare = " ".join(x for x in (noun, where) if x) or "that one"
    obj = " ".join(x for x in (noun or ("the one" if where else "it"), where) if x)
    has_words = noun is not None or where is not None
    frame = _FRAMES.get(intent.da, "{bare}.")
    return frame.format(obj=obj, bare=bare[0].upper() + bare[1:], tail=f", {bare}" if has_words else "")
