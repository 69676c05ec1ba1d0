"""WordNet loaded once without NLTK's multilingual sense map: the same English synsets, lemmas and
lemmatisation as NLTK's stock reader (the synonym augmenter and the extractor use only these)."""

from __future__ import annotations

import pytest
from nltk.corpus.reader.wordnet import WordNetCorpusReader

from corpus_tools.perception.wordnet_offline import load_wordnet, wordnet_available

pytestmark = pytest.mark.skipif(not wordnet_available(), reason="WordNet is not installed")

WORDS = ["cup", "mug", "drawer", "cupboard", "red", "take", "open", "bottle", "that", "please", "yes", "shelf",
         "green", "hand", "over", "show", "ball", "fine", "okay", "cabinet"]


def test_the_shared_reader_skips_the_sense_map_and_reads_english_alike() -> None:
    from nltk.corpus import wordnet

    ours = load_wordnet()
    assert ours is wordnet and ours.map30 is None  # the object nlpaug and WordNetLemmatizer use
    stock = WordNetCorpusReader(ours.root, None)  # NLTK's own reader on the same files
    assert stock.map30 is not None
    for word in WORDS:
        for pos in (None, "n", "v", "a", "r"):
            mine, theirs = ours.synsets(word, pos=pos), stock.synsets(word, pos=pos)
            assert [s.name() for s in mine] == [s.name() for s in theirs], (word, pos)
            assert [[(lem.name(), lem.count()) for lem in s.lemmas()] for s in mine] == \
                   [[(lem.name(), lem.count()) for lem in s.lemmas()] for s in theirs]
        assert ours.morphy(word + "s") == stock.morphy(word + "s")
