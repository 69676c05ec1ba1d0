"""Training-run folders: what DAgger and DQN write beside their checkpoints, and how a run's
checkpoint is found again (the DQN warm start and `qnet:` policy specs)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from corpus_tools.core.errors import InputError
from corpus_tools.core.tables import atomic_write_text, write_csv

#: Offset of the evaluation dialogues' seeds (disjoint from the rollout seeds, which are < 2**31).
EVAL_SEED_OFFSET = 2**40


def write_history(history: list[dict[str, Any]], out: Path, meta: dict[str, Any]) -> None:
    """metrics.json (meta + rows) and metrics.csv (rows) in `out`, each written atomically."""
    atomic_write_text(json.dumps({**meta, "history": history}, indent=1) + "\n", out / "metrics.json")
    write_csv(history, out / "metrics.csv")


def ckpt_name(episode: int) -> str:
    return f"ckpt_{episode:02d}"


def resolve_init(path: Path) -> Path:
    """A checkpoint folder, or a DAgger output folder's checkpoint of the `init_episode` that
    run was configured with (recorded in its metrics.json)."""
    if (path / "model.safetensors").is_file():
        return path
    try:
        episode = int(json.loads((path / "metrics.json").read_text(encoding="utf-8"))["config"]["init_episode"])
    except (OSError, ValueError, KeyError, TypeError):
        raise InputError(path, "neither a checkpoint nor a DAgger output folder (no metrics.json with "
                               "config.init_episode)") from None
    nested = path / ckpt_name(episode)
    if (nested / "model.safetensors").is_file():
        return nested
    raise InputError(path, f"neither a checkpoint nor a DAgger output folder with {nested.name}/")
