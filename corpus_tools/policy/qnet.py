"""The HEL Q-network of the seed: two fully connected layers, dropout 0.1, an output layer (ReLU hidden).

    q(s, ·) = W3 · drop(relu(W2 · drop(relu(W1 · s + b1)) + b2)) + b3

drop(h) = h * m / (1 - p), m ~ Bernoulli(1 - p), in training; the identity in evaluation. The
trainers draw the masks of a whole burst of gradient steps at once (`dropout_masks`) and step
the network with `QNetTrainer`: its backward pass and Adam written out, without autograd.

Used as a classifier over HEL actions by DAgger (cross-entropy on expert labels) and as
a Q-function by DQN. Saved as safetensors + JSON config (no pickle); the config records the
sha256 of the weights, and `load` refuses a folder whose weights differ from it, do not fit the
configured network exactly, or hold NaN/inf values.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from contextlib import contextmanager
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
        drawing their own: the training-mode network that `QNetTrainer.forward` computes."""
        if masks is None:
            return self.net(obs)
        fc1, _, _, fc2, _, _, out = self.net
        return out(torch.relu(fc2(torch.relu(fc1(obs)) * masks[0])) * masks[1])

    def dropout_masks(self, shape: tuple[int, ...], rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """Training-mode dropout masks of both hidden layers for inputs of batch shape `shape`:
        1 / (1 - p) where u < 1 - p, else 0, as nn.Dropout draws them, with u = numpy's float32
        uniform draw (`rng.random(dtype=np.float32)`: the top 24 bits of a 32-bit draw r over 2^24).
        The comparison is made on r itself, two r from each raw 64-bit output of the bit generator,
        which gives the same masks in half the time (the same stream too wherever each layer's
        count of draws is even; an odd count drops its last 32 bits, which `rng.random` would keep
        for its next draw); numpy's generator is several times faster than torch's CPU one."""
        keep = 1.0 - self.cfg.dropout
        bound = math.ceil(float(np.float32(keep)) * 2**24) << 8  # u < keep  <=>  r < bound
        scale = np.float32(1.0 / keep)
        masks = []
        for h in (self.cfg.hidden1, self.cfg.hidden2):
            n = math.prod(shape) * h
            r = rng.bit_generator.random_raw((n + 1) // 2).view(np.uint32)[:n].reshape(*shape, h)
            kept = r < np.uint32(bound) if bound < 2**32 else np.ones(r.shape, bool)
            masks.append(torch.from_numpy(np.multiply(kept, scale, dtype=np.float32)))
        return masks[0], masks[1]

    @torch.no_grad()
    def greedy(self, obs: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """argmax_a q(s, a) of the evaluation network (no dropout) over a batch, restricted to legal
        actions when a mask is given; the layers are applied directly, whatever the module's mode."""
        fc1, _, _, fc2, _, _, out = self.net
        x = torch.as_tensor(obs, dtype=torch.float32)
        q = out(torch.relu(fc2(torch.relu(fc1(x))))).numpy()
        if mask is not None:
            q = np.where(mask.astype(bool), q, -np.inf)
        return q.argmax(axis=-1)

    def save(self, folder: str | Path, extra: dict | None = None) -> None:
        """Write model.safetensors + config.json into `folder` (each file atomically)."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / ".model.safetensors.tmp"
        # clone: under a QNetTrainer the parameters are views of one shared vector, which safetensors refuses
        save_file({k: v.detach().clone() for k, v in self.state_dict().items()}, str(tmp))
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


@contextmanager
def subnormals_flushed() -> Iterator[None]:
    """Flush subnormal floats (|x| < 1.2e-38) to zero inside the block, then back to torch's default.

    Adam's first moment of a weight whose gradient stays 0 (a unit dropped or silent on every
    row) decays by beta1 per step into the subnormal range, where this CPU's arithmetic is tens
    of times slower: about a fifth of a gradient step's time late in a burst. Flushed, such a
    moment becomes 0 a few steps earlier; the weight moves by less than its rounding either way."""
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


class QNetTrainer:
    """Adam steps of a `QNetwork` with the backward pass written out instead of autograd.

    Under autograd and torch.optim a gradient step of this small network cost about 2 ms on one
    core, mostly per-operation dispatch and graph bookkeeping; written out it is about 30 tensor
    operations. With the dropout masks m1, m2 of the step (`QNetwork.dropout_masks`):

        forward    z1 = x W1ᵀ + b1    h1 = relu(z1) m1    z2 = h1 W2ᵀ + b2    h2 = relu(z2) m2
                   q = h2 W3ᵀ + b3
        backward   given dq = ∂L/∂q (the caller's loss), with d_k = ∂h_k/∂z_k = 1[z_k > 0] m_k:
                   dW3 = dqᵀ h2     db3 = Σ_rows dq     dz2 = (dq W3) d2
                   dW2 = dz2ᵀ h1    db2 = Σ_rows dz2    dz1 = (dz2 W2) d1
                   dW1 = dz1ᵀ x     db1 = Σ_rows dz1
        clipping   g *= min(1, max_grad_norm / (|g| + 1e-6))      (clip_grad_norm_; 0 = off)
        Adam       t += 1    m = β1 m + (1 - β1) g    v = β2 v + (1 - β2) g²
                   θ -= lr / (1 - β1^t) · m / (sqrt(v / (1 - β2^t)) + eps)    (torch.optim.Adam)

    θ and g are one flat vector each; the network's parameters become views of θ, so the network
    (greedy actions, state_dict, save) always holds the current weights (one trainer per network:
    a second one would take the parameters over). Measured on one core: about 0.2 ms a step.
    """

    def __init__(self, net: QNetwork, lr: float, max_grad_norm: float = 0.0,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8) -> None:
        self.net, self.lr, self.max_grad_norm, self.betas, self.eps = net, lr, max_grad_norm, betas, eps
        fc1, _, _, fc2, _, _, out = net.net
        params = [p for layer in (fc1, fc2, out) for p in (layer.weight, layer.bias)]
        self.theta = torch.cat([p.detach().reshape(-1) for p in params])
        self.grad, self.m, self.v = (torch.zeros_like(self.theta) for _ in range(3))
        self.t = 0
        self.w1, self.b1, self.w2, self.b2, self.w3, self.b3 = self._views(self.theta, params)
        self.grads = self._views(self.grad, params)
        for p, view in zip(params, (self.w1, self.b1, self.w2, self.b2, self.w3, self.b3), strict=True):
            p.data = view
        self._saved: tuple[torch.Tensor, ...] = ()

    @staticmethod
    def _views(flat: torch.Tensor, like: list[torch.Tensor]) -> list[torch.Tensor]:
        sizes = [p.numel() for p in like]
        return [v.view_as(p) for v, p in zip(flat.split(sizes), like, strict=True)]

    def forward(self, x: torch.Tensor, masks: tuple[torch.Tensor, torch.Tensor],
                out: torch.Tensor | None = None) -> torch.Tensor:
        """q of a training minibatch (written into `out` if given); keeps what `step` needs."""
        h1 = torch.addmm(self.b1, x, self.w1.t()).relu_()
        d1 = torch.sign(h1).mul_(masks[0])  # sign(relu(z)) = 1[z > 0]
        h1.mul_(masks[0])
        h2 = torch.addmm(self.b2, h1, self.w2.t()).relu_()
        d2 = torch.sign(h2).mul_(masks[1])
        h2.mul_(masks[1])
        self._saved = (x, h1, d1, h2, d2)
        return torch.addmm(self.b3, h2, self.w3.t(), out=out)

    def backward(self, dq: torch.Tensor) -> None:
        """g = ∂L/∂θ of the last `forward`, given dq = ∂L/∂q."""
        x, h1, d1, h2, d2 = self._saved
        gw1, gb1, gw2, gb2, gw3, gb3 = self.grads
        torch.mm(dq.t(), h2, out=gw3)
        torch.sum(dq, 0, out=gb3)
        dz2 = torch.mm(dq, self.w3).mul_(d2)
        torch.mm(dz2.t(), h1, out=gw2)
        torch.sum(dz2, 0, out=gb2)
        dz1 = torch.mm(dz2, self.w2).mul_(d1)
        torch.mm(dz1.t(), x, out=gw1)
        torch.sum(dz1, 0, out=gb1)

    def step(self, dq: torch.Tensor) -> None:
        """One gradient step: backward from dq, clipping, Adam."""
        self.backward(dq)
        g, (beta1, beta2) = self.grad, self.betas
        if self.max_grad_norm:
            g.mul_((self.max_grad_norm / (torch.linalg.vector_norm(g) + 1e-6)).clamp_(max=1.0))
        self.t += 1
        self.m.lerp_(g, 1 - beta1)
        self.v.mul_(beta2).addcmul_(g, g, value=1 - beta2)
        denom = self.v.sqrt().div_(math.sqrt(1 - beta2 ** self.t)).add_(self.eps)
        self.theta.addcdiv_(self.m, denom, value=-self.lr / (1 - beta1 ** self.t))
