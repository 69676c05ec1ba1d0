"""Text normalisation shared by DA training and prediction, so both see ASR-like text.

`normalise` maps the training texts and the texts to classify onto one recogniser-like form
(lower-case, one backchannel spelling, no fragments, punctuation or filled pauses, one spelling
variant, no immediate repetitions), so a classifier never learns cues such as "?" that speech
recogniser output lacks. The steps are one `tokenizers` normaliser that `train-da` saves inside
the model folder's tokenizer, so `transformers.pipeline` on raw text normalises as `predict-da` does
(an older folder's `textnorm.json` is put into its tokenizer on loading). The steps, in order: docs/ARCHITECTURE.md,
"Text normalisation and augmentation".
"""

from __future__ import annotations

import dataclasses
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tokenizers import Regex, normalizers

from corpus_tools.core import tables
from corpus_tools.core.config import section_from_dict
from corpus_tools.core.errors import InputError

#: file in a model folder holding the normaliser settings
NORM_FILE = "textnorm.json"
#: key of the settings inside NORM_FILE
NORM_KEY = "corpus_tools_normalise"

FILLERS = ("uh", "um", "uhm", "er", "erm")
BACKCHANNELS = ("uh-huh", "uh huh", "uhhuh", "mm-hmm", "mm hmm", "mmhmm", "mhmm", "mhm", "mm-hm", "mmhm")
VARIANTS = {"ok": "okay", "o.k.": "okay", "okey": "okay", "colour": "color", "colours": "colors",
            "grey": "gray", "yea": "yeah"}

#: a word cut off by a self-repair ("green-"): no word character, apostrophe or hyphen before it,
#: none (nor a hyphen) after its hyphen
FRAGMENT = r"(?<![\w'-])[\w']+-(?![\w-])"
#: what step 4 turns into a space (apostrophes are deleted before it, hyphens after it)
PUNCT = r"[^\w\s-]|_"
#: the first of two equal whitespace-separated words (the lookahead's backreference needs
#: Oniguruma, the regex engine of the `tokenizers` library)
REPEAT = r"(?<!\S)(\S+)\s+(?=\1(?!\S))"


def _escape(text: str) -> str:
    """`text` as a literal in an Oniguruma pattern."""
    return re.sub(r"([\\.^$|?*+()\[\]{}-])", r"\\\1", text)


def _words(words: list[str]) -> Regex:
    """Any of `words` as a whole whitespace-separated word (longest first)."""
    alternatives = "|".join(_escape(w) for w in sorted(words, key=len, reverse=True))
    return Regex(r"(?<!\S)(?:" + alternatives + r")(?!\S)")


@dataclass(frozen=True)
class TextNormConfig:
    """What `normalise` does; every step can be switched off.

    lowercase: step 1. backchannel: the spelling backchannels are unified to (step 2; "" leaves them).
    drop_fragments, strip_punctuation, collapse_repeats: steps 3, 4 and 7.
    fillers: words deleted as filled pauses (step 5). variants: spelling -> canonical form (step 6;
    single words, and no canonical form is itself a spelling to replace).
    """

    lowercase: bool = True
    backchannel: str = "mhm"
    drop_fragments: bool = True
    strip_punctuation: bool = True
    fillers: tuple[str, ...] = FILLERS
    variants: dict[str, str] = field(default_factory=lambda: dict(VARIANTS))
    collapse_repeats: bool = True

    def __post_init__(self) -> None:
        words = [*self.fillers, *self.variants, *self.variants.values()]
        if any(not isinstance(w, str) or not w or re.search(r"\s", w) for w in words):
            raise ValueError("fillers and variants must be single words")
        if set(self.variants.values()) & set(self.variants):
            raise ValueError("a variant's canonical form must not itself be a variant")

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: object = "<config>") -> TextNormConfig:
        return section_from_dict(cls, data, source, section=NORM_KEY)


def build_normalizer(cfg: TextNormConfig) -> normalizers.Normalizer:
    """The steps of `cfg` as a `tokenizers` normaliser: the one implementation of `normalise`.

    A tokenizer that runs it before its own normalisation (`DAClassifier`, `train-da`'s saved
    tokenizer) classifies raw text exactly as the model was trained, in any library that loads
    tokenizer.json. Words are whitespace-separated runs; the result has single spaces, no
    leading or trailing ones.
    """
    steps: list[normalizers.Normalizer] = [normalizers.Lowercase()] if cfg.lowercase else []
    if cfg.backchannel:
        spellings = "|".join(_escape(v) for v in sorted(BACKCHANNELS, key=len, reverse=True))
        steps.append(normalizers.Replace(Regex(r"(?i)\b(?:" + spellings + r")\b"), cfg.backchannel))
    if cfg.drop_fragments:
        steps.append(normalizers.Replace(Regex(FRAGMENT), " "))
    if cfg.strip_punctuation:
        steps += [normalizers.Replace("'", ""), normalizers.Replace(Regex(PUNCT), " "), normalizers.Replace("-", " ")]
    if cfg.fillers:
        steps.append(normalizers.Replace(_words(list(cfg.fillers)), " "))
    for canonical in sorted(set(cfg.variants.values())):
        steps.append(normalizers.Replace(_words([k for k, v in cfg.variants.items() if v == canonical]), canonical))
    if cfg.collapse_repeats:
        steps.append(normalizers.Replace(Regex(REPEAT), ""))
    steps += [normalizers.Replace(Regex(r"\s+"), " "), normalizers.Strip()]
    return normalizers.Sequence(steps)


class TextNormaliser:
    """`normalise` for one `TextNormConfig`: `normalizer` is the `tokenizers` normaliser doing it."""

    def __init__(self, config: TextNormConfig = TextNormConfig()) -> None:
        self.config = config
        self.normalizer = build_normalizer(config)

    def __call__(self, text: str) -> str:
        """The normalised text (docs/ARCHITECTURE.md, "Text normalisation and augmentation")."""
        return self.normalizer.normalize_str(text)

    def save(self, folder: str | Path) -> None:
        """Write the settings as `{NORM_KEY: {...}}` to `folder/NORM_FILE` (atomically)."""
        payload = {NORM_KEY: dataclasses.asdict(self.config)}
        tables.atomic_write_text(json.dumps(payload, indent=2) + "\n", Path(folder) / NORM_FILE)

    @classmethod
    def load(cls, folder: str | Path) -> TextNormaliser | None:
        """The normaliser a folder's NORM_FILE holds; None without one.

        Model folders written before the normaliser moved into the tokenizer hold it there.
        """
        path = Path(folder) / NORM_FILE
        if not path.is_file():
            return None
        try:
            data = json.loads(path.read_text(encoding="utf-8"))[NORM_KEY]
        except (ValueError, KeyError, TypeError):
            raise InputError(path, f"not a JSON object with a {NORM_KEY!r} entry") from None
        if not isinstance(data, dict):
            raise InputError(path, f"{NORM_KEY!r} must be a JSON object")
        return cls(TextNormConfig.from_dict(data, path))


def normalise(text: str) -> str:
    """`text` under the default `TextNormConfig`."""
    return _DEFAULT(text)


_DEFAULT = TextNormaliser()
