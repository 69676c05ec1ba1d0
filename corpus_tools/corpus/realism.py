"""Lexical measures of a corpus's wording (the part of the realism report that needs no model).

`corpus_tools.evaluation.realism` adds the split-dependent and model-based
measures; `corpus-tools synth` writes these into `synth_report.json`
(`lexical`). Definitions: docs/DATA_DICTIONARY.md, "Realism report".
"""

from __future__ import annotations

import re
from collections import Counter
from typing import Any

import numpy as np
import pandas as pd

#: Acts whose wording carries content (the top-10 share is averaged over these).
CONTENT_DAS = ("instruct", "explain", "check", "query-yn", "query-w", "clarify", "reply-w")
_WORD = re.compile(r"[a-z]+(?:'[a-z]+)?")


def tokens(text: str) -> list[str]:
    """Lower-case word tokens ("there's" stays one token, "red-" becomes "red")."""
    return _WORD.findall(text.lower())


def lexical_measures(utts: pd.DataFrame) -> dict[str, Any]:
    """Word types, distinct strings per utterance, long utterances and the content-DA top-10 share.

    `utts` has the columns `text`, `da` and `norm` (the tokens joined by spaces).
    """
    words = [tokens(t) for t in utts["text"]]
    top10 = {}
    for da in CONTENT_DAS:
        strings = utts.loc[utts["da"] == da, "norm"]
        if len(strings):
            top10[da] = sum(n for _, n in Counter(strings).most_common(10)) / len(strings)
    return {
        "n_utterances": len(utts),
        "word_types": len({w for ws in words for w in ws}),
        "distinct_strings_per_utterance": utts["norm"].nunique() / len(utts),
        "share_over_10_words": float(np.mean([len(ws) > 10 for ws in words])),
        "content_da_top10_share": float(np.mean(list(top10.values()))) if top10 else None,
        "content_da_top10_by_da": top10,
    }


def utterance_frame(texts: list[str], das: list[str]) -> pd.DataFrame:
    """The `text`/`da`/`norm` frame `lexical_measures` reads."""
    return pd.DataFrame({"text": texts, "da": das, "norm": [" ".join(tokens(t)) for t in texts]})
