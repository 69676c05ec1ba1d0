"""Pinning a benchmark process to one CPU, so that its figures are single-core ones."""

from __future__ import annotations

import os


def pin_to_one_core(cpu: int | None = None) -> None:
    """Run this process on CPU `cpu` only (default: the first CPU it may use); a no-op where the
    platform cannot pin."""
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0)) if cpu is None else cpu})
