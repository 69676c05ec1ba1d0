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
from typing import Any

#: WordNet part of speech -> the Penn Treebank tag nlpaug maps back to it
_PENN = {"n": "NN", "v": "VB", "a": "JJ", "s": "JJ", "r": "RB"}
#: tag for words WordNet does not know; nlpaug's synonym augmenter skips it
NO_SYNSET_TAG = "DT"


@functools.cache
def load_wordnet() -> Any:
    """NLTK's WordNet (`nltk.corpus.wordnet`, the object nlpaug and the lemmatiser use), loaded
    once and without the multilingual sense map.

    NLTK's reader builds `map30` when it loads: it reads `index.sense` twice to map WordNet 3.0
    onto itself (its version check compares a version number with a corpus name, so it never
    matches), about 60 % of the load. Only the multilingual (OMW) functions use that map, and
    nothing here does, so the lazy loader is pointed at a reader class that skips it before it
    loads (a private attribute of NLTK's `LazyCorpusLoader`; nltk is pinned to 3.10).
    LookupError or OSError where the database is not installed.
    """
    from nltk.corpus import wordnet
    from nltk.corpus.reader.wordnet import WordNetCorpusReader
    from nltk.corpus.util import LazyCorpusLoader

    class MonolingualWordNet(WordNetCorpusReader):
        def map_wn(self, version: str = "wordnet") -> None:
            return None

    if isinstance(wordnet, LazyCorpusLoader):
        wordnet._LazyCorpusLoader__reader_cls = MonolingualWordNet
    wordnet.ensure_loaded()
    return wordnet


@functools.cache
def wordnet_available() -> bool:
    """True if NLTK can read the WordNet database offline."""
    try:
        load_wordnet()
    except (LookupError, OSError):
        return False
    return True


@functools.lru_cache(maxsize=65536)
def _word_tag(word: str) -> str:
    wordnet = load_wordnet()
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
