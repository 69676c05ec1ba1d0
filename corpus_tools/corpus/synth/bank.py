"""The generator's phrase banks: corpus_tools/data/synth/phrases.yaml as named constants.

The wording lives in the data file (the format is described at its top); this module reads it
once, checks its shape, and names every bank, so the dialogue model (talk.py, eld.py, hel.py)
refers to `bank.ELD_YES` like any constant. Banks come out as tuples in the file's order, the
sequences the seeded draws index into. `OOD_FAMILIES` maps a home bank to its held-out-style
family by value (`Talk.pick` swaps them when `SynthConfig.style` is `ood`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from corpus_tools.core.config import load_yaml

#: A phrase: (template, dialogue act), or (template, (initiative act, answering act)).
Phrase = tuple[str, str | tuple[str, ...]]
Words = tuple[str, ...]
Phrases = tuple[Phrase, ...]
PHRASES_FILE = Path(__file__).resolve().parents[2] / "data" / "synth" / "phrases.yaml"


@dataclass(frozen=True)
class PhraseBook:
    """The banks, lexicons and held-out-style families of one phrase file."""

    banks: Mapping[str, tuple[Any, ...]]
    lexicons: Mapping[str, dict[str, Words]]
    ood: Mapping[str, tuple[Any, ...]]

    def ood_families(self) -> dict[tuple[Any, ...], tuple[Any, ...]]:
        """Home bank -> its held-out-style family, keyed by the home bank's items."""
        return {self.banks[name]: family for name, family in self.ood.items()}


def _item(value: Any, where: str) -> str | Phrase:
    """A template, or [template, act] / [template, [act, act]] as a tuple."""
    if isinstance(value, str):
        return value
    if (isinstance(value, list) and len(value) == 2 and isinstance(value[0], str)
            and (isinstance(value[1], str)
                 or (isinstance(value[1], list) and value[1] and all(isinstance(d, str) for d in value[1])))):
        da = value[1] if isinstance(value[1], str) else tuple(value[1])
        return value[0], da
    raise ValueError(f"{where}: {value!r} is neither a quoted template nor [template, act(s)]")


def _items(value: Any, where: str, banks: Mapping[str, tuple[Any, ...]]) -> tuple[Any, ...]:
    """A list of items, or {extends: BANK, add: [...]}: an earlier bank's items followed by more."""
    if isinstance(value, dict):
        if not set(value) <= {"extends", "add"} or value.get("extends") not in banks:
            raise ValueError(f"{where}: expected {{extends: <an earlier bank>, add: [...]}}, got {value!r}")
        return banks[value["extends"]] + _items(value.get("add", []), where, banks)
    if not isinstance(value, list):
        raise ValueError(f"{where}: expected a list, got {type(value).__name__}")
    items = tuple(_item(v, where) for v in value)
    if len({isinstance(i, str) for i in items}) > 1:
        raise ValueError(f"{where}: mixes templates and [template, act] phrases")
    return items


def load_phrase_book(path: Path = PHRASES_FILE) -> PhraseBook:
    """Read and check a phrase file (ValueError naming the bank when its shape is wrong)."""
    data = load_yaml(path)
    if set(data) != {"banks", "lexicons", "ood"}:
        raise ValueError(f"{path}: expected the sections banks, lexicons, ood; got {sorted(data)}")
    banks: dict[str, tuple[Any, ...]] = {}
    for name, value in data["banks"].items():
        banks[name] = _items(value, f"{path}: banks.{name}", banks)
        if not banks[name]:
            raise ValueError(f"{path}: banks.{name} is empty")
    lexicons = {name: {str(word): _items(v, f"{path}: lexicons.{name}.{word}", banks) for word, v in words.items()}
                for name, words in data["lexicons"].items()}
    ood = {}
    for name, value in data["ood"].items():
        if name not in banks:
            raise ValueError(f"{path}: ood.{name} names no home bank")
        ood[name] = _items(value, f"{path}: ood.{name}", banks)
    return PhraseBook(banks, lexicons, ood)


_BOOK = load_phrase_book()

SHORT_YES: Words = _BOOK.banks["SHORT_YES"]
ELD_READY: Words = _BOOK.banks["ELD_READY"]
ELD_POLITE: Words = _BOOK.banks["ELD_POLITE"]
THINGS: Words = _BOOK.banks["THINGS"]
PEOPLE: Words = _BOOK.banks["PEOPLE"]
WHEN: Words = _BOOK.banks["WHEN"]
FOODS: Words = _BOOK.banks["FOODS"]
PLACES: Words = _BOOK.banks["PLACES"]
ACTIVITY: Words = _BOOK.banks["ACTIVITY"]
NARRATIVE: Words = _BOOK.banks["NARRATIVE"]
NARRATIVE_NO_LOC: Words = _BOOK.banks["NARRATIVE_NO_LOC"]
REASONS: Words = _BOOK.banks["REASONS"]
OFF_TASK: Words = _BOOK.banks["OFF_TASK"]
ELD_SELF_TALK: Words = _BOOK.banks["ELD_SELF_TALK"]
ELD_ABANDON: Words = _BOOK.banks["ELD_ABANDON"]
ELD_ABANDON_LINK: Words = _BOOK.banks["ELD_ABANDON_LINK"]
ELD_OPEN_OBJECT: Phrases = _BOOK.banks["ELD_OPEN_OBJECT"]
ELD_LOC_SUFFIX: Words = _BOOK.banks["ELD_LOC_SUFFIX"]
ELD_LOC_SUFFIX_GUESS: Words = _BOOK.banks["ELD_LOC_SUFFIX_GUESS"]
ELD_OPEN_LOC_ONLY: Phrases = _BOOK.banks["ELD_OPEN_LOC_ONLY"]
ELD_OPEN_NEITHER: Phrases = _BOOK.banks["ELD_OPEN_NEITHER"]
ELD_GIVE_OBJECT: Words = _BOOK.banks["ELD_GIVE_OBJECT"]
ELD_GIVE_ATTR: Words = _BOOK.banks["ELD_GIVE_ATTR"]
ELD_CLARIFY_ATTR: Words = _BOOK.banks["ELD_CLARIFY_ATTR"]
ELD_GIVE_LOC: Words = _BOOK.banks["ELD_GIVE_LOC"]
ELD_GIVE_LOC_GUESS: Words = _BOOK.banks["ELD_GIVE_LOC_GUESS"]
ELD_DONT_KNOW: Phrases = _BOOK.banks["ELD_DONT_KNOW"]
ELD_DEICTIC_LOC: Words = _BOOK.banks["ELD_DEICTIC_LOC"]
ELD_DEICTIC_OBJ: Words = _BOOK.banks["ELD_DEICTIC_OBJ"]
ELD_YES: Words = _BOOK.banks["ELD_YES"]
ELD_YES_LOC: Words = _BOOK.banks["ELD_YES_LOC"]
ELD_NO: Words = _BOOK.banks["ELD_NO"]
ELD_NO_LOC: Words = _BOOK.banks["ELD_NO_LOC"]
ELD_NOT_THERE: Words = _BOOK.banks["ELD_NOT_THERE"]
ELD_NAMED_DEIXIS: Words = _BOOK.banks["ELD_NAMED_DEIXIS"]
ELD_CLARIFY_X: Words = _BOOK.banks["ELD_CLARIFY_X"]
ELD_NO_CORRECT: Words = _BOOK.banks["ELD_NO_CORRECT"]
ELD_THANKS: Words = _BOOK.banks["ELD_THANKS"]
ELD_ACK: Words = _BOOK.banks["ELD_ACK"]
ELD_REGUESS: Phrases = _BOOK.banks["ELD_REGUESS"]
ELD_TELL_LOC: Phrases = _BOOK.banks["ELD_TELL_LOC"]
ELD_GIVE_UP: Phrases = _BOOK.banks["ELD_GIVE_UP"]
ELD_QUERY_YN: Words = _BOOK.banks["ELD_QUERY_YN"]
ELD_QUERY_W: Words = _BOOK.banks["ELD_QUERY_W"]
ELD_ALIGN: Words = _BOOK.banks["ELD_ALIGN"]
ELD_CHECK: Words = _BOOK.banks["ELD_CHECK"]
ELD_CLARIFY_OTHER: Words = _BOOK.banks["ELD_CLARIFY_OTHER"]
ELD_OPEN_SELF: Words = _BOOK.banks["ELD_OPEN_SELF"]
REPAIR_OPEN: Words = _BOOK.banks["REPAIR_OPEN"]
HEL_REPAIR_LOC: Words = _BOOK.banks["HEL_REPAIR_LOC"]
HEL_REPAIR_OBJ: Words = _BOOK.banks["HEL_REPAIR_OBJ"]
ELD_REPEAT: Words = _BOOK.banks["ELD_REPEAT"]
HEL_READY: Words = _BOOK.banks["HEL_READY"]
HEL_ASK_OBJECT: Phrases = _BOOK.banks["HEL_ASK_OBJECT"]
HEL_ASK_ATTR: Words = _BOOK.banks["HEL_ASK_ATTR"]
HEL_ASK_LOC: Words = _BOOK.banks["HEL_ASK_LOC"]
HEL_ASK_LOC_AGAIN: Words = _BOOK.banks["HEL_ASK_LOC_AGAIN"]
HEL_VERIFY_TYPE: Phrases = _BOOK.banks["HEL_VERIFY_TYPE"]
HEL_VERIFY_LOC: Phrases = _BOOK.banks["HEL_VERIFY_LOC"]
HEL_OPEN_TALK: Phrases = _BOOK.banks["HEL_OPEN_TALK"]
HEL_CONFIRM: Phrases = _BOOK.banks["HEL_CONFIRM"]
ELD_CONFIRM_YES: Words = _BOOK.banks["ELD_CONFIRM_YES"]
ELD_CONFIRM_NO: Words = _BOOK.banks["ELD_CONFIRM_NO"]
HEL_NOT_HERE: Phrases = _BOOK.banks["HEL_NOT_HERE"]
HEL_SHOW_PLAIN: Phrases = _BOOK.banks["HEL_SHOW_PLAIN"]
HEL_SHOW_NAMED: Phrases = _BOOK.banks["HEL_SHOW_NAMED"]
HEL_TAKEOUT_TALK: Phrases = _BOOK.banks["HEL_TAKEOUT_TALK"]
HEL_HANDOVER: Phrases = _BOOK.banks["HEL_HANDOVER"]
HEL_PUTBACK: Phrases = _BOOK.banks["HEL_PUTBACK"]
HEL_ACK: Words = _BOOK.banks["HEL_ACK"]
HEL_BACKCHANNEL: Words = _BOOK.banks["HEL_BACKCHANNEL"]
HEL_OFF_TASK_REPLY: Words = _BOOK.banks["HEL_OFF_TASK_REPLY"]
HEL_WELCOME: Words = _BOOK.banks["HEL_WELCOME"]
HEL_YES: Words = _BOOK.banks["HEL_YES"]
HEL_NOT_YET: Words = _BOOK.banks["HEL_NOT_YET"]
HEL_DESCRIBE: Words = _BOOK.banks["HEL_DESCRIBE"]
HEL_SORRY: Words = _BOOK.banks["HEL_SORRY"]
FILLERS: Words = _BOOK.banks["FILLERS"]
MARKERS: Words = _BOOK.banks["MARKERS"]
ELD_NAMES: Words = _BOOK.banks["ELD_NAMES"]
HEL_NAMES: Words = _BOOK.banks["HEL_NAMES"]
SIZES: Words = _BOOK.banks["SIZES"]
SUBLOC_BEFORE: Words = _BOOK.banks["SUBLOC_BEFORE"]
SUBLOC_AFTER: Words = _BOOK.banks["SUBLOC_AFTER"]
LOC_PREP_CONTAINER: Words = _BOOK.banks["LOC_PREP_CONTAINER"]
LOC_PREP_SURFACE: Words = _BOOK.banks["LOC_PREP_SURFACE"]
LANDMARK_PREP: Words = _BOOK.banks["LANDMARK_PREP"]
#: Safe word-for-word variants (`Talk.finish`); scene words are never varied.
LEXICON: dict[str, Words] = _BOOK.lexicons["LEXICON"]
#: Adverbs a speaker slips in after a pronoun or copula ("could you just", "it's probably").
ADVERB_AFTER: dict[str, Words] = _BOOK.lexicons["ADVERB_AFTER"]
#: Out-of-inventory descriptors of objects by type ("tea cup"; not annotated).
USES: dict[str, Words] = _BOOK.lexicons["USES"]
#: The held-out style: a home bank's items -> its family's.
OOD_FAMILIES: dict[tuple[Any, ...], tuple[Any, ...]] = _BOOK.ood_families()
