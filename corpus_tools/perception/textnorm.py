"""Text normalisation shared by DA training and prediction, so both see ASR-like text.

`normalise` maps the training texts and the texts to classify onto one recogniser-like form
(lower-case, one backchannel spelling, no fragments, punctuation or filled pauses, one spelling
variant, no immediate repetitions), so a classifier never learns cues such as "?" that speech
recogniser output lacks. `train-da` stores the `TextNormConfig` in the model folder's
`textnorm.json` and `DAClassifier.load` reads it back. The steps, in order: docs/ARCHITECTURE.md,
"Text normalisation and augmentation".
"""

from __future__ import annotations

import dataclasses
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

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

_FRAGMENT = re.compile(r"(?<![\w'-])[\w']+-(?![\w-])")
_PUNCT = re.compile(r"[^\w\s-]|_")


@dataclass(frozen=True)
class TextNormConfig:
    """What `normalise` does; every step can be switched off.

    lowercase: step 1. backchannel: the spelling backchannels are unified to (step 2; "" leaves them).
    drop_fragments, strip_punctuation, collapse_repeats: steps 3, 4 and 7.
    fillers: words deleted as filled pauses (step 5). variants: spelling -> canonical form (step 6).
    """

    lowercase: bool = True
    backchannel: str = "mhm"
    drop_fragments: bool = True
    strip_punctuation: bool = True
    fillers: tuple[str, ...] = FILLERS
    variants: dict[str, str] = field(default_factory=lambda: dict(VARIANTS))
    collapse_repeats: bool = True

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: object = "<config>") -> TextNormConfig:
        return section_from_dict(cls, data, source, section=NORM_KEY)


class TextNormaliser:
    """`normalise` with compiled patterns for one `TextNormConfig`."""

    def __init__(self, config: TextNormConfig = TextNormConfig()) -> None:
        self.config = config
        variants = sorted(BACKCHANNELS, key=len, reverse=True)
        self._backchannel = re.compile(r"\b(?:" + "|".join(re.escape(v) for v in variants) + r")\b", re.I)
        self._fillers = frozenset(config.fillers)

    def __call__(self, text: str) -> str:
        """The normalised text (docs/ARCHITECTURE.md, "Text normalisation and augmentation")."""
        cfg = self.config
        if cfg.lowercase:
            text = text.lower()
        if cfg.backchannel:
            text = self._backchannel.sub(cfg.backchannel, text)
        if cfg.drop_fragments:
            text = _FRAGMENT.sub(" ", text)
        if cfg.strip_punctuation:
            text = _PUNCT.sub(lambda m: "" if m.group() == "'" else " ", text.replace("'", "")).replace("-", " ")
        words = [cfg.variants.get(w, w) for w in text.split() if w not in self._fillers]
        if cfg.collapse_repeats:
            words = [w for i, w in enumerate(words) if i == 0 or w != words[i - 1]]
        return " ".join(words)

    def save(self, folder: str | Path) -> None:
        """Write the settings as `{NORM_KEY: {...}}` to `folder/NORM_FILE` (atomically)."""
        payload = {NORM_KEY: dataclasses.asdict(self.config)}
        tables.atomic_write_text(json.dumps(payload, indent=2) + "\n", Path(folder) / NORM_FILE)

    @classmethod
    def load(cls, folder: str | Path) -> TextNormaliser | None:
        """The normaliser a model folder was trained with; None when it has no NORM_FILE (raw text)."""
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
