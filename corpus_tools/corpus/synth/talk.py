"""Realisation: phrase templates and referents into transcribed utterances with human variation.

`expand` realises the template grammar of the phrase banks (bank.py); `Talk` draws, per session,
each speaker's `Idiolect` and preferences over phrasings, and turns a template into the words one
speaker would say (synonyms, descriptors, sub-locations, landmarks, fillers, false starts, repairs,
addressing the other by name). Every draw comes from the session's dialogue generator, in the
order the dialogue model asks for them.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from corpus_tools.core.config import Inventory
import corpus_tools.corpus.synth.bank as bank
from corpus_tools.corpus.synth.bank import Phrase
from corpus_tools.corpus.synth.config import SynthConfig
from corpus_tools.corpus.synth.truth import ELD, HEL

#: Disfluency scale (`Talk.finish`) of routine moves, of memory retrieval and of corrections.
ROUTINE, RETRIEVAL, CORRECTION = 0.6, 2.5, 2.0


@dataclass(frozen=True)
class Idiolect:
    """How one speaker of one session talks: drawn per session, so sessions differ in style.

    `verbosity` scales narrative, reasons and hedges; `fillers` are the
    speaker's own few fillers; `disfluency` scales fillers and false starts;
    `polite` the chance of "please"-like additions; `descriptive` the chance
    of out-of-inventory descriptors and sub-locations. Frame preferences
    (which phrasings of a bank the speaker favours) are drawn lazily by `Talk`.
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
        fillers = tuple(str(f) for f in rng.choice(bank.FILLERS, size=3, replace=False))
        markers = tuple(str(f) for f in rng.choice(bank.MARKERS, size=3, replace=False))
        names = bank.ELD_NAMES if speaker == ELD else bank.HEL_NAMES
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


class Talk:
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
            key = bank.OOD_FAMILIES.get(key, key)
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
                return f"{self.uniform(bank.SUBLOC_BEFORE)} {w}"
            others = [o for o in self.inv.locations if o != loc]
            if others and self.chance(0.5):   # another place as landmark: "the drawer under the shelf"
                return f"{w} {self.uniform(bank.LANDMARK_PREP)} the {self.uniform(others)}"
            return f"{w} {self.uniform(bank.SUBLOC_AFTER)}"
        return w

    def locn(self, loc: str, feats: list[str], speaker: str = ELD) -> str:
        return "the " + self._place_word(loc, feats, speaker)

    def loc(self, loc: str, feats: list[str], speaker: str = ELD) -> str:
        """'in the drawer', 'inside my cupboard', 'at the back of the shelf' (the preposition fits the place)."""
        w = self._place_word(loc, feats, speaker)
        surface = loc in self.cfg.surface_locations or w.split()[0] in self.cfg.surface_locations
        det = self.pick(("the", "the", "the", "my", "that", "our") if speaker == ELD else ("the", "the", "that"))
        prep = self.pick(bank.LOC_PREP_SURFACE if surface else bank.LOC_PREP_CONTAINER)
        return f"{prep} {det} {w}"

    def np(self, type_: str | None, attr: str | None, feats: list[str], speaker: str, det: str | None = None) -> str:
        """Noun phrase for an object: 'the red cup', 'my big tea mug', 'the blue one' (+ colour repair for ELD)."""
        det = det or self.pick(("the", "the", "the", "my", "that") if speaker == ELD else ("the", "the", "a"))
        head = self.word(type_, feats) if type_ else "one"
        style = self.style[speaker]
        pre = ""
        if type_ and self.chance(self.cfg.p_descriptor * 2 * style.descriptive):
            feats.append("descriptor")
            pre = self.uniform(bank.SIZES) + " " if self.chance(0.5) else ""
            head = f"{self.uniform(bank.USES.get(type_, bank.SIZES))} {head}" if not pre or self.chance(0.3) else head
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
            thing = self.uniform(bank.THINGS)
        return f" {self.uniform(bank.LANDMARK_PREP)} {thing}"

    def fill(self, template: str) -> str:
        """Fill the free slots of narrative grammars ({who}, {when}, {activity}, {thing})."""
        values = {"who": lambda: self.uniform(bank.PEOPLE), "when": lambda: self.uniform(bank.WHEN),
                  "activity": lambda: expand(self.uniform(bank.ACTIVITY), self.rng),
                  "thing": lambda: self.uniform(bank.THINGS), "food": lambda: self.uniform(bank.FOODS),
                  "place": lambda: self.uniform(bank.PLACES)}
        for key, value in values.items():
            while "{" + key + "}" in template:
                template = template.replace("{" + key + "}", value(), 1)
        return template

    def _paraphrase(self, words: list[str], style: Idiolect) -> list[str]:
        """Word-level variation: a speaker's verbs and hedges ("get" -> "fetch", "think" -> "reckon") and an
        adverb after a pronoun or copula ("could you just get", "it's probably in") by her verbosity."""
        out = [self.uniform(bank.LEXICON[w]) if w in bank.LEXICON and self.chance(0.4) else w for w in words]
        slots = [i for i, w in enumerate(out[:-1]) if w.lower() in bank.ADVERB_AFTER]
        if len(out) >= 4 and slots and self.chance(0.2 + 0.6 * style.verbosity):
            i = self.uniform(slots)
            out.insert(i + 1, self.uniform(bank.ADVERB_AFTER[out[i].lower()]))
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
        if len(words) > 1 and words[0].lower() not in bank.MARKERS and self.chance(style.marker_rate):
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


def phrase(talk: Talk, phrases: Sequence[Phrase], answering: bool = False) -> tuple[str, str]:
    """Pick a phrase; a form with two acts is the first as an initiative, the second as an answer."""
    template, da = talk.pick(phrases)
    template = expand(template, talk.rng)
    if isinstance(da, str):
        return template, da
    return template, da[1] if answering else da[0]

