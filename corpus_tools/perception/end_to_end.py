"""End-to-end perception: the simulator's clean intent -> a corpus utterance -> trained perception.

`EndToEndPerception`, the environment's `perceive` hook, realises an intent as a held-out corpus
utterance (`utterances.UtterancePool`), classifies that text with the trained `DAClassifier` and
reads it with the `ActionExtractor`, so the interaction manager sees realistic perception errors and
the classifier's own confidence. Templates, back-off and caching: docs/ARCHITECTURE.md, "End-to-end
perception".
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from corpus_tools.core.errors import InputError
from corpus_tools.core.spec import Heard, Intent, IntentCodec, IntentCodes
from corpus_tools.perception.extractor import ActionExtractor, Extraction, Lexicon
from corpus_tools.perception.utterances import UtterancePool


# --------------------------------------------------------------------------- the perception hook

class EndToEndPerception:
    """`perceive(clean_intent, rng) -> Intent`: realise, classify, extract (docs/ARCHITECTURE.md,
    "End-to-end perception")."""

    def __init__(self, pool: UtterancePool, da_model_dir: str | Path, extractor_dir: str | Path,
                 batch_size: int = 64) -> None:
        from corpus_tools.perception.classifier import DAClassifier  # torch: only to classify, not to realise

        self.pool = pool
        self.inventory = pool.inventory
        self.classifier = DAClassifier.load(da_model_dir, batch_size=batch_size, cache_size=0)
        unknown = sorted(set(self.classifier.labels) - set(self.inventory.da_tags))
        if unknown:
            raise InputError(da_model_dir, f"classifier labels {unknown} are not in the DA inventory")
        path = Path(extractor_dir)
        self.extractor = ActionExtractor(Lexicon.load(path / "lexicon.json" if path.is_dir() else path))
        self.codec = IntentCodec(self.inventory)
        self._da: dict[str, tuple[str, float]] = {}  # text -> (DA, calibrated probability)
        self._ext: dict[tuple[str, str | None], Extraction] = {}
        self.last_text: str | None = None
        self.last_texts: list[str] = []

    @property
    def n_classified(self) -> int:
        """Distinct strings the classifier has seen so far."""
        return len(self._da)

    def classify(self, texts: Sequence[str]) -> list[str | None]:
        """DA per text; the strings not classified before go to the classifier in one batch."""
        return [d for d, _ in self.classify_with_confidence(texts)]

    def classify_with_confidence(self, texts: Sequence[str]) -> list[tuple[str | None, float]]:
        """(DA, the classifier's calibrated probability of it) per text ((None, NaN) for no words);
        the strings not classified before go to the classifier in one batch."""
        new = [t for t in dict.fromkeys(texts) if t and t not in self._da]
        if new:
            labels, probs = self.classifier.predict_with_confidence(new)
            self._da.update(zip(new, zip(labels, probs.tolist())))
        return [self._da[t] if t else (None, float("nan")) for t in texts]

    def _extract(self, text: str, point: str | None) -> Extraction:
        key = (text, point)
        if key not in self._ext:
            self._ext[key] = self.extractor.extract(text, point)
        return self._ext[key]

    def _perceived(self, clean: Intent, text: str, da: str | None) -> Intent:
        ext = self._extract(text, clean.point_target) if text else Extraction()
        return Intent(da=da, type=ext.type, attribute=ext.attribute, location=ext.location, object=ext.object,
                      point_target=clean.point_target, ho_action=clean.ho_action)

    def perceive(self, clean: Intent, rng: np.random.Generator) -> Intent:
        """The single environment's hook."""
        text = self.pool.realise_text(clean, rng)
        self.last_text = text
        return self._perceived(clean, text, self.classify([text])[0])

    __call__ = perceive

    def perceive_batch(self, codes: IntentCodes, rng: np.random.Generator) -> Heard:
        """The batched environment's hook: the perceived codes and the classifier's calibrated
        probability of each act's DA (NaN for silence), which the observation's confidence bucket
        then shows instead of one drawn from the calibration table."""
        intents = self.codec.decode_many(codes)
        texts = [self.pool.realise_text(i, rng) for i in intents]
        self.last_texts = texts
        heard = self.classify_with_confidence(texts)
        perceived = [self._perceived(i, t, d) for i, t, (d, _) in zip(intents, texts, heard)]
        return Heard(self.codec.encode_many(perceived), np.array([c for _, c in heard], np.float64))
