"""The `{speaker}-ref` tier: its keys, its value syntax, and the rule by which moves are annotated.

Value syntax (docs/ANNOTATION.md): space-separated `key=value` (stated explicitly in the move)
and `key~value` (meant, resolved from the context) tokens, keys from REF_KEYS in that order, e.g.
`type=cup color~red location=drawer object~red-cup`. `format_ref` writes it (`synth`),
`split_ref` reads its syntax (`parse`, which then checks the values against the inventory).

Annotation rule of the explicit level (`annotate_referents`, applied to every utterance the
generator writes): a referent is annotated only when the move itself shows it.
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

The intent level (`intended_referents`): what the speaker meant, resolved in
context, written `key~value` beside the explicit `key=value`. A meant type or
colour the words leave open is added when the words refer to an object without
naming that slot ("the red one", "the red", "it", "that one": ellipsis and
anaphora), a meant location when they say "there" / "here"; what a pronoun or
deictic refers to in the dialogue (`anaphor`: the object HEL shows for "yes
that's it" / "no, not that one", the place HEL opened for "no, not there") is
added when the words hold one. An explicit value is always part of the intent.
"""

from __future__ import annotations

import re
from typing import Mapping

from corpus_tools.core.config import Inventory

#: Keys of the `{speaker}-ref` tier, in the order they are written (`type=cup color=red location=drawer`).
REF_KEYS = ("type", "color", "location", "object")
#: `key=value`: stated explicitly in the move; `key~value`: meant, resolved from the context.
REF_EXPLICIT, REF_INFERRED = "=", "~"
#: Words that refer only through a gesture or the context (rule 3 above).
DEICTIC_WORDS = frozenset({"this", "that", "these", "those", "here", "there"})
#: Words that refer to an object or a place without naming it (anaphora, deixis, "the red one").
REFERRING_WORDS = DEICTIC_WORDS | {"it", "one", "them"}
PLACE_WORDS = frozenset({"there", "here"})


# ----------------------------------------------------------------------------- value syntax


def format_ref(explicit: Mapping[str, str], intent: Mapping[str, str]) -> str | None:
    """The tier value of one utterance: explicit keys as `key=value`, the rest of the intent as
    `key~value`, in REF_KEYS order; None when the utterance refers to nothing."""
    merged = {**intent, **explicit}
    parts = [f"{k}{REF_EXPLICIT if k in explicit else REF_INFERRED}{merged[k]}" for k in REF_KEYS if k in merged]
    return " ".join(parts) or None


def split_ref(value: str) -> dict[str, tuple[str, bool]]:
    """`type=cup color~red` -> {key: (value, stated explicitly)}; ValueError naming the token when
    the syntax is wrong (a token without one `=`/`~` and a key and a value, an unknown or repeated key)."""
    given: dict[str, tuple[str, bool]] = {}
    for token in value.split():
        cut = min((i for i in (token.find(REF_EXPLICIT), token.find(REF_INFERRED)) if i >= 0), default=-1)
        key, sep, val = (token[:cut], token[cut], token[cut + 1:]) if cut >= 0 else (token, "", "")
        if not sep or not key or not val or REF_EXPLICIT in val or REF_INFERRED in val:
            raise ValueError(f"malformed referent {token!r} in {value!r} (expected key=value or key~value)")
        if key not in REF_KEYS:
            raise ValueError(f"unknown referent key {key!r} (expected one of {', '.join(REF_KEYS)})")
        if key in given:
            raise ValueError(f"referent key {key!r} given twice")
        given[key] = (val, sep == REF_EXPLICIT)
    return given


# ----------------------------------------------------------------------------- the annotation rule


def slots(type_: str | None = None, attr: str | None = None, loc: str | None = None) -> dict[str, str]:
    """Referents as tier keys (the ones given)."""
    refs: dict[str, str] = {}
    if type_:
        refs["type"] = type_
    if attr:
        refs["color"] = attr
    if loc:
        refs["location"] = loc
    return refs


def words_of(text: str) -> list[str]:
    """Lower-case letter runs: "there's" -> there, s; "red-" -> red."""
    return re.findall(r"[a-z]+", text.lower())


def target_slots(target: str | None, inv: Inventory) -> dict[str, str]:
    """Slots a gesture target shows: a location id, or an object id's type and colour."""
    if target is None:
        return {}
    if target in inv.locations:
        return {"location": target}
    attr, type_ = inv.split_object(target) or (None, None)
    return slots(type_, attr)


def with_object(refs: Mapping[str, str], inv: Inventory) -> dict[str, str]:
    """`refs` in REF_KEYS order, with `object` whenever type and colour are both given."""
    out = {k: v for k, v in refs.items() if k != "object"}
    if "type" in out and "color" in out:
        out["object"] = inv.object_id(out["color"], out["type"])
    return {k: out[k] for k in REF_KEYS if k in out}


def annotate_referents(text: str, meant: Mapping[str, str], point: str | None, ho_target: str | None,
                       inv: Inventory) -> dict[str, str]:
    """The explicit level of one utterance under the module docstring's rule.

    `meant` holds what the speaker means; a meant value is annotated when the
    words name it, the speaker's pointing adds what it shows (unless the words
    name another value for a slot it shows), and a deictic word without
    pointing takes the target of the speaker's own H-O action.
    """
    words = words_of(text)
    joined = f" {' '.join(words)} "
    named = {k: v for k, v in meant.items()
             if any(f" {' '.join(words_of(w))} " in joined for w in (v, *inv.synonyms.get(v, ())))}
    gesture = target_slots(point, inv) if point is not None else (
        target_slots(ho_target, inv) if DEICTIC_WORDS.intersection(words) else {})
    refs = {**gesture, **named} if all(named.get(k, v) == v for k, v in gesture.items()) else named
    return with_object(refs, inv)


def intended_referents(text: str, meant: Mapping[str, str], anaphor: Mapping[str, str],
                       explicit: Mapping[str, str], inv: Inventory) -> dict[str, str]:
    """The intent level of one utterance (module docstring): the explicit referents, plus the
    meant type/colour the words leave open when they refer to an object (a referring word, or the
    other of type/colour named), the meant location when they say there/here, and what a
    referring word refers to in the dialogue (`anaphor`)."""
    words = set(words_of(text))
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
    return with_object(intent, inv)
