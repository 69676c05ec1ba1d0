"""What DAgger and DQN training write beside their checkpoints, and the seeds they evaluate on."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from corpus_tools.core.tables import atomic_write_text, write_csv

#: Offset of the evaluation dialogues' seeds (disjoint from the rollout seeds, which are < 2**31).
EVAL_SEED_OFFSET = 2**40


def write_history(history: list[dict[str, Any]], out: Path, meta: dict[str, Any]) -> None:
    """metrics.json (meta + rows) and metrics.csv (rows) in `out`, each written atomically."""
    atomic_write_text(json.dumps({**meta, "history": history}, indent=1) + "\n", out / "metrics.json")
    write_csv(history, out / "metrics.csv")
