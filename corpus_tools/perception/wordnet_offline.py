"""WordNet without NLTK's download server: detection and a WordNet-derived POS tagger.

NLTK's WordNet reader works offline once the database is copied into
`<NLTK_DATA>/corpora/wordnet/` (see scripts/install_wordnet.sh). nlpaug's
WordNet synonym augmenter also calls `nltk.pos_tag`, whose perceptron model is
a separate download; `wordnet_pos_tag` replaces it with the part of speech
under which WordNet knows a word best (summed sense counts), which is all the
augmenter uses the tag for: choosing synsets of the right part of speech.
"""

from __future__ import annotations

import functools
from collections import defaultdict

#: WordNet part of speech -> the Penn Treebank tag nlpaug maps back to it
_PENN = {"n": "NN", "v": "VB", "a": "JJ", "s": "JJ", "r": "RB"}
#: tag for words WordNet does not know; nlpaug's synonym augmenter skips it
NO_SYNSET_TAG = "DT"


@functools.cache
def wordnet_available() -> bool:
    """True if NLTK can read the WordNet database offline."""
    try:
        from nltk.corpus import wordnet
        wordnet.ensure_loaded()
    except (LookupError, OSError):
        return False
    return True


@functools.lru_cache(maxsize=65536)
def _word_tag(word: str) -> str:
    from nltk.corpus import wordnet

    scores: dict[str, int] = defaultdict(int)
    order: list[str] = []
    for synset in wordnet.synsets(word.lower()):
        pos = "a" if synset.pos() == "s" else synset.pos()
        if pos not in scores:
            order.append(pos)
        scores[pos] += 1 + sum(lemma.count() for lemma in synset.lemmas() if lemma.name().lower() == word.lower())
    if not order:
        return NO_SYNSET_TAG
    best = max(order, key=lambda p: (scores[p], -order.index(p)))
    return _PENN[best]


def wordnet_pos_tag(tokens: list[str]) -> list[tuple[str, str]]:
    """Tag tokens as `nltk.pos_tag` does, from WordNet alone (no tagger model needed)."""
    return [(tok, _word_tag(tok)) for tok in tokens]
