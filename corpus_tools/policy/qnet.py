"""The HEL Q-network of the seed: two fully connected layers, dropout 0.1, an output layer (ReLU hidden).

    q(s, ·) = W3 · drop(relu(W2 · drop(relu(W1 · s + b1)) + b2)) + b3

drop(h) = h * m / (1 - p), m ~ Bernoulli(1 - p), in training; the identity in evaluation. The
trainers draw the masks of a whole burst of gradient steps at once (`dropout_masks`).

Used as a classifier over HEL actions by DAgger (cross-entropy on expert labels) and as
a Q-function by DQN. Saved as safetensors + JSON config (no pickle); the config records the
sha256 of the weights, and `load` refuses a folder whose weights differ from it, do not fit the
configured network exactly, or hold NaN/inf values.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import nn

from corpus_tools.core.errors import InputError
from corpus_tools.core.tables import atomic_write_text, check_state_dict, sha256_file

WEIGHTS_FILE = "model.safetensors"


@dataclass(frozen=True)
class QNetConfig:
    obs_dim: int
    n_actions: int
    hidden1: int = 128
    hidden2: int = 64
    dropout: float = 0.1


class QNetwork(nn.Module):
    def __init__(self, cfg: QNetConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.net = nn.Sequential(
            nn.Linear(cfg.obs_dim, cfg.hidden1), nn.ReLU(), nn.Dropout(cfg.dropout),
            nn.Linear(cfg.hidden1, cfg.hidden2), nn.ReLU(), nn.Dropout(cfg.dropout),
            nn.Linear(cfg.hidden2, cfg.n_actions),
        )

    def forward(self, obs: torch.Tensor, masks: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
        """q(s, ·); with `masks` (`dropout_masks`) the two dropout layers multiply by them instead of
        drawing their own (a burst of gradient steps draws all of its masks at once)."""
        if masks is None:
            return self.net(obs)
        fc1, _, _, fc2, _, _, out = self.net
        return out(torch.relu(fc2(torch.relu(fc1(obs)) * masks[0])) * masks[1])

    def dropout_masks(self, shape: tuple[int, ...], rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """Training-mode dropout masks of both hidden layers for inputs of batch shape `shape`:
        1 / (1 - p) with probability 1 - p, else 0, as nn.Dropout draws them. numpy's generator
        draws them several times faster than torch's CPU one, which dominated a gradient step."""
        keep = 1.0 - self.cfg.dropout
        scale = np.float32(1.0 / keep)
        m1, m2 = ((rng.random((*shape, h), dtype=np.float32) < keep) * scale
                  for h in (self.cfg.hidden1, self.cfg.hidden2))
        return torch.from_numpy(m1), torch.from_numpy(m2)

    @torch.no_grad()
    def greedy(self, obs: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """argmax_a q(s, a) over a batch, restricted to legal actions when a mask is given."""
        was_training = self.training
        self.eval()
        q = self(torch.as_tensor(obs, dtype=torch.float32)).numpy()
        self.train(was_training)
        if mask is not None:
            q = np.where(mask.astype(bool), q, -np.inf)
        return q.argmax(axis=-1)

    def save(self, folder: str | Path, extra: dict | None = None) -> None:
        """Write model.safetensors + config.json into `folder` (each file atomically)."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / ".model.safetensors.tmp"
        save_file({k: v.detach().contiguous() for k, v in self.state_dict().items()}, str(tmp))
        tmp.replace(folder / WEIGHTS_FILE)
        meta = {"qnet": asdict(self.cfg), "weights_sha256": sha256_file(folder / WEIGHTS_FILE), **(extra or {})}
        atomic_write_text(json.dumps(meta, indent=2, sort_keys=True), folder / "config.json")

    @classmethod
    def load(cls, folder: str | Path) -> "QNetwork":
        folder = Path(folder)
        weights = folder / WEIGHTS_FILE
        try:
            meta = json.loads((folder / "config.json").read_text())
            net = cls(QNetConfig(**meta["qnet"]))
            if not weights.is_file():
                raise InputError(folder, f"no {WEIGHTS_FILE}: not a Q-network checkpoint (safetensors only)")
            if meta.get("weights_sha256") != sha256_file(weights):
                raise InputError(weights, "checksum differs from the one in config.json (damaged or foreign weights)")
            state = load_file(str(weights))
            check_state_dict(weights, state, net.state_dict())
            net.load_state_dict(state, strict=True)
        except (OSError, KeyError, TypeError, ValueError, RuntimeError, SafetensorError) as exc:
            raise InputError(folder, f"not a Q-network checkpoint ({exc.__class__.__name__}: {exc})") from None
        net.eval()
        return net
