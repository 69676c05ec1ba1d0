"""What annotators and the recogniser do to a placed move: annotation noise and recognition errors.

`annotation_noise` swaps a move's DA label for a plausible neighbour (`DA_NEIGHBOURS`) at
`SynthConfig.da_noise`, more often for short and long turns; `recognise` writes the recogniser's
output to the utterance tier (`p_asr_error`, `p_asr_minor`) and keeps the transcript as
`text_clean`. Each draws from its own generator of the session.
"""

from __future__ import annotations

import re
from dataclasses import replace
from typing import Sequence

import numpy as np

from corpus_tools.corpus.synth.config import SynthConfig
from corpus_tools.corpus.synth.truth import Move

#: Plausible neighbours for annotation noise (an annotator's likely confusions).
DA_NEIGHBOURS: dict[str, tuple[str, ...]] = {
    "instruct": ("explain",), "explain": ("instruct", "clarify"), "check": ("query-yn", "align"),
    "align": ("check", "query-yn"), "query-yn": ("check", "align"), "query-w": ("query-yn",),
    "acknowledge": ("ready", "reply-y"), "reply-y": ("acknowledge",), "reply-n": ("explain", "clarify"),
    "reply-w": ("clarify", "explain"), "clarify": ("reply-w", "explain"), "ready": ("acknowledge",),
}


def annotation_noise(rng: np.random.Generator, move: Move, rate: float, tags: Sequence[str]) -> Move:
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


def recognise(rng: np.random.Generator, move: Move, cfg: SynthConfig) -> Move:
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
