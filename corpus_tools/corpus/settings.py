"""Settings of the corpus stages: the `split:` config section and the split stage's own inputs.

Light (no pandas), so `corpus-tools split --help` and the workflow's config check import it fast.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, get_args

Protocol = Literal["session", "random"]
PROTOCOLS: tuple[str, ...] = get_args(Protocol)


@dataclass(frozen=True)
class SplitConfig:
    """The corpus's one session split and how the DA rows follow it."""

    #: seed of both splits (sessions, and rows under the random protocol)
    seed: int = 0
    #: DA rows: `session` = each row takes its session's split; `random` = the paper's 80/10/10 of rows,
    #: rows of held-out test sessions left out
    protocol: Protocol = "session"
    #: validation fraction of the sessions (and, under `random`, of the remaining rows)
    val: float = 0.1
    #: test fraction of the sessions (and, under `random`, of the remaining rows)
    test: float = 0.1

    def __post_init__(self) -> None:
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {PROTOCOLS}")
        if not (0 < self.val < 1 and 0 < self.test < 1 and self.val + self.test < 1):
            raise ValueError("val and test must lie in (0, 1) with val + test < 1")


def split_inputs(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, type=Path, help="da_examples.parquet (from `parse`)")
