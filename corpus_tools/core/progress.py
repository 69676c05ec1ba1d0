"""Progress bars for long stages: tqdm on a terminal, plain periodic log lines in a log file.

A tqdm bar redraws itself with carriage returns; written to a Snakemake log file every frame
stays (a paper-scale train_da.log grew to 135 KB). Where stderr is not a terminal, `progress`
gives the same bar as one log line at the start, at most one every `LOG_EVERY_S` seconds, and
one at the end.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Iterable
from typing import Any, TypeVar

from tqdm import tqdm

T = TypeVar("T")
log = logging.getLogger("corpus_tools.progress")

#: seconds between two progress lines in a log file
LOG_EVERY_S = 30.0


class LogLinesBar(tqdm):
    """A tqdm bar that logs its text as one plain line per refresh (no carriage returns)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("mininterval", LOG_EVERY_S)
        kwargs.setdefault("maxinterval", LOG_EVERY_S * 4)
        super().__init__(*args, ascii=True, ncols=80, **kwargs)

    def display(self, msg: str | None = None, pos: int | None = None) -> bool:
        log.info("%s", msg if msg is not None else self.__str__())
        return True


def progress_bar(iterable: Iterable[T] | None = None, *, enabled: bool = True, **kwargs: Any) -> tqdm:
    """`tqdm(iterable, **kwargs)` on a terminal, `LogLinesBar` otherwise; nothing when not `enabled`."""
    cls = tqdm if sys.stderr.isatty() else LogLinesBar
    return cls(iterable, disable=not enabled, **kwargs)
