"""The HEL Q-network of the seed: two fully connected layers, dropout 0.1, an output layer (ReLU hidden).

Used as a classifier over HEL actions by DAgger and as a Q-function by DQN. `QNetTrainer` steps it
with its backward pass and Adam written out in numpy (no autograd), on dropout masks drawn for a
burst of steps at once (`dropout_masks`, `dropout_mask_chunks`). Saved as safetensors + JSON
config recording the weights' sha256; `load` refuses a folder that does not match it exactly or
holds NaN/inf values. Details: docs/ARCHITECTURE.md, "policy".
"""

from __future__ import annotations

import functools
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
from threadpoolctl import ThreadpoolController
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

    def forward(self, obs: torch.Tensor,
                masks: tuple[np.ndarray | torch.Tensor, np.ndarray | torch.Tensor] | None = None) -> torch.Tensor:
        """q(s, ·); with `masks` (`dropout_masks`) the two dropout layers multiply by them instead of
        drawing their own: the training-mode network that `QNetTrainer.forward` computes."""
        if masks is None:
            return self.net(obs)
        fc1, _, _, fc2, _, _, out = self.net
        m1, m2 = (torch.as_tensor(m) for m in masks)
        return out(torch.relu(fc2(torch.relu(fc1(obs)) * m1)) * m2)

    def dropout_masks(self, shape: tuple[int, ...], rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Training-mode dropout masks of both hidden layers for inputs of batch shape `shape`
        (float32 arrays [*shape, hidden]): 1 / (1 - p) where u < 1 - p, else 0, as nn.Dropout draws
        them, with u = numpy's float32 uniform draw (`rng.random(dtype=np.float32)`: the top 24 bits
        of a 32-bit draw r over 2^24). The comparison is made on r itself, two r from each raw 64-bit
        output of the bit generator, which gives the same masks in half the time (the same stream
        too wherever each layer's count of draws is even; an odd count drops its last 32 bits, which
        `rng.random` would keep for its next draw); numpy's generator is several times faster than
        torch's CPU one. Layer 1's draws come first, then layer 2's."""
        masks = []
        for h in (self.cfg.hidden1, self.cfg.hidden2):
            out = np.empty((*shape, h), np.float32)
            self._draw_masks(rng.bit_generator, out, np.empty(out.shape, bool))
            masks.append(out)
        return masks[0], masks[1]

    def dropout_mask_chunks(self, shape: tuple[int, ...], rng: np.random.Generator,
                            rows: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """`dropout_masks(shape, rng)` in pieces of `rows` along the first axis: the same masks, and
        `rng` left in the same state (at once, on the call). Each piece is drawn into a reused buffer
        when its turn comes and holds until the next is drawn: a DQN burst's masks (K = 500 steps)
        are about 50 MB, which, drawn at once, page-fault into fresh memory and stream through it on
        every burst, while a piece of a few steps stays in cache. Layer 2's draws follow all of layer
        1's in the stream, so its pieces come from a copy of the bit generator advanced past those
        (`advance`, PCG64's jump ahead); where pieces would split a raw output (an odd count of
        draws), or the bit generator cannot jump, the masks are drawn at once and sliced."""
        inner, hidden, bits = math.prod(shape[1:]), (self.cfg.hidden1, self.cfg.hidden2), rng.bit_generator
        if not hasattr(bits, "advance") or any(rows * inner * h % 2 for h in hidden):
            whole = self.dropout_masks(shape, rng)
            return ((whole[0][i:i + rows], whole[1][i:i + rows]) for i in range(0, shape[0], rows))
        raw = [(shape[0] * inner * h + 1) // 2 for h in hidden]  # 64-bit outputs of each layer
        layers = []
        for skip in (0, raw[0]):
            layer = type(bits)()
            layer.state = bits.state
            layers.append(layer.advance(skip))
        state = bits.state
        bits.advance(raw[0] + raw[1])  # past both layers; advance clears the buffered 32-bit half, keep it
        bits.state = {**bits.state, "has_uint32": state["has_uint32"], "uinteger": state["uinteger"]}
        return self._mask_pieces(shape, rows, layers)

    def _mask_pieces(self, shape: tuple[int, ...], rows: int,
                     layers: list[np.random.BitGenerator]) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """The pieces of `dropout_mask_chunks`, drawn from one bit generator per layer."""
        buffers = [(np.empty((rows, *shape[1:], h), np.float32), np.empty((rows, *shape[1:], h), bool))
                   for h in (self.cfg.hidden1, self.cfg.hidden2)]
        for start in range(0, shape[0], rows):
            n = min(rows, shape[0] - start)
            for bits, (out, kept) in zip(layers, buffers, strict=True):
                self._draw_masks(bits, out[:n], kept[:n])
            yield buffers[0][0][:n], buffers[1][0][:n]

    def _draw_masks(self, bits: np.random.BitGenerator, out: np.ndarray, kept: np.ndarray) -> None:
        """Fill `out` with masks from the next (out.size + 1) // 2 raw outputs of `bits` (`kept`: a
        bool scratch buffer of out's shape)."""
        keep = 1.0 - self.cfg.dropout
        bound = math.ceil(float(np.float32(keep)) * 2**24) << 8  # u < keep  <=>  r < bound
        r = bits.random_raw((out.size + 1) // 2).view(np.uint32)[:out.size].reshape(out.shape)
        if bound < 2**32:
            np.less(r, np.uint32(bound), out=kept)
            np.multiply(kept, np.float32(1.0 / keep), out=out)
        else:
            out.fill(1.0)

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
            cfg = QNetConfig(**meta["qnet"])
            if not weights.is_file():
                raise InputError(folder, f"no {WEIGHTS_FILE}: not a Q-network checkpoint (safetensors only)")
            if meta.get("weights_sha256") != sha256_file(weights):
                raise InputError(weights, "checksum differs from the one in config.json (damaged or foreign weights)")
            state = load_file(str(weights))
            with torch.device("meta"):  # shapes only: a config asking for huge layers allocates nothing
                shapes = cls(cfg).state_dict()
            check_state_dict(weights, state, shapes)
            net = cls(cfg)  # as large as the weights on disk
            net.load_state_dict(state, strict=True)
        except (OSError, KeyError, TypeError, ValueError, RuntimeError, SafetensorError) as exc:
            raise InputError(folder, f"not a Q-network checkpoint ({exc.__class__.__name__}: {exc})") from None
        net.eval()
        return net


@functools.cache
def _blas() -> ThreadpoolController:
    return ThreadpoolController()


@contextmanager
def step_numerics() -> Iterator[None]:
    """Gradient steps' numerics inside the block: subnormal floats (|x| < 1.2e-38) flushed to zero
    and numpy's BLAS on this thread only; torch's defaults again after it.

    Adam's first moment of a weight whose gradient stays 0 (a unit dropped or silent on every
    row) decays by beta1 per step into the subnormal range, where this CPU's arithmetic is tens
    of times slower: about a fifth of a gradient step's time late in a burst. Flushed, such a
    moment becomes 0 a few steps earlier; the weight moves by less than its rounding either way.
    The flag is the calling thread's (torch.set_flush_denormal sets the CPU's control register,
    which numpy's arithmetic obeys too), so BLAS must not hand a product to a worker thread: one
    thread also keeps the results independent of the machine's core count."""
    torch.set_flush_denormal(True)
    try:
        with _blas().limit(limits=1, user_api="blas"):
            yield
    finally:
        torch.set_flush_denormal(False)


class QNetTrainer:
    """Adam steps of a `QNetwork` on numpy float32 arrays, the backward pass written out.

    Under autograd and torch.optim a gradient step of this small network cost about 2 ms on one
    core, mostly per-operation dispatch and graph bookkeeping. Written out, the 8 matrix products
    (about 0.1 ms, near this core's float32 peak) are most of it; the rest is some 25 small
    operations, plus the callers' loss gradient, where torch's per-operation cost (3-10 µs) is
    several times numpy's (about 1 µs). So θ, the buffers and the callers' gradients are numpy:
    ufuncs writing into buffers kept per batch size (`out=`, no temporaries), about 0.16 ms a
    step on one core. With the dropout masks m1, m2 of the step (`QNetwork.dropout_masks`,
    0 or 1 / (1 - p)):

        forward    z1 = x W1ᵀ + b1    d1 = 1[z1 > 0] m1    h1 = z1 d1      (= relu(z1) m1)
                   z2 = h1 W2ᵀ + b2   d2 = 1[z2 > 0] m2    h2 = z2 d2
                   q = h2 W3ᵀ + b3
        backward   given dq = ∂L/∂q (the caller's loss), with d_k = ∂h_k/∂z_k:
                   dW3 = dqᵀ h2     db3 = 1ᵀ dq     dz2 = (dq W3) d2
                   dW2 = dz2ᵀ h1    db2 = 1ᵀ dz2    dz1 = (dz2 W2) d1
                   dW1 = dz1ᵀ x     db1 = 1ᵀ dz1                         (1ᵀ: sum over rows)
        clipping   g *= min(1, max_grad_norm / (|g| + 1e-6))      (clip_grad_norm_; 0 = off)
        Adam       t += 1    m = β1 m + (1 - β1) g    v = β2 v + (1 - β2) g²
                   θ -= lr / (1 - β1^t) · m / (sqrt(v / (1 - β2^t)) + eps)    (torch.optim.Adam)

    Adam's constants are folded: the trainer keeps m̃ = m / (1 - β1) and ṽ = v / (1 - β2), so that

        m̃ = β1 m̃ + g    ṽ = β2 ṽ + g²    θ -= m̃ / (sqrt(ṽ) · s / c + eps / c)
        with c = lr (1 - β1) / (1 - β1^t),  s = sqrt((1 - β2) / (1 - β2^t)),

    the same update in 10 passes over θ instead of 13 (equal up to float32 rounding).

    θ and g are flat float32 vectors (numpy); the network's parameters become torch views of θ
    (`torch.from_numpy`), so the network (greedy actions, state_dict, save) always holds the
    current weights (one trainer per network: a second one would take the parameters over).
    Run the steps inside `step_numerics()`. numpy's BLAS rounds differently from torch's: a step
    equals autograd + torch.optim.Adam from the same weights to float32 rounding, while two
    free-running trainings part once some unit's pre-activation near 0 takes the other sign.
    """

    def __init__(self, net: QNetwork, lr: float, max_grad_norm: float = 0.0,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8) -> None:
        self.net, self.lr, self.max_grad_norm, self.betas, self.eps = net, lr, max_grad_norm, betas, eps
        fc1, _, _, fc2, _, _, out = net.net
        params = [p for layer in (fc1, fc2, out) for p in (layer.weight, layer.bias)]
        self.theta = np.concatenate([p.detach().numpy().reshape(-1) for p in params]).astype(np.float32)
        self.grad, self.m, self.v, self._tmp = (np.zeros_like(self.theta) for _ in range(4))
        self.t = 0
        self.w1, self.b1, self.w2, self.b2, self.w3, self.b3 = self._views(self.theta, params)
        self.grads = self._views(self.grad, params)
        for p, view in zip(params, (self.w1, self.b1, self.w2, self.b2, self.w3, self.b3), strict=True):
            p.data = torch.from_numpy(view)
        self._buffers: dict[int, dict[str, np.ndarray]] = {}
        self._saved: tuple[np.ndarray, dict[str, np.ndarray]] | None = None

    @staticmethod
    def _views(flat: np.ndarray, like: list[torch.Tensor]) -> list[np.ndarray]:
        ends = np.cumsum([p.numel() for p in like])
        return [flat[end - p.numel():end].reshape(p.shape) for end, p in zip(ends, like, strict=True)]

    def _buffers_for(self, b: int) -> dict[str, np.ndarray]:
        """Activations and their gradients for minibatches of b rows (made once per b)."""
        if b not in self._buffers:
            h1, h2, n_out = len(self.b1), len(self.b2), len(self.b3)
            shapes = {"h1": h1, "d1": h1, "dz1": h1, "h2": h2, "d2": h2, "dz2": h2, "q": n_out}
            self._buffers[b] = {k: np.empty((b, n), np.float32) for k, n in shapes.items()}
            self._buffers[b]["ones"] = np.ones((1, b), np.float32)
        return self._buffers[b]

    def forward(self, x: np.ndarray, masks: tuple[np.ndarray, np.ndarray],
                out: np.ndarray | None = None) -> np.ndarray:
        """q of a training minibatch (float32 [B, obs_dim]), written into `out` if given, else into
        a buffer that the next forward of the same batch size overwrites; keeps what `step` needs."""
        buf = self._buffers_for(len(x))
        h1, d1, h2, d2 = buf["h1"], buf["d1"], buf["h2"], buf["d2"]
        np.matmul(x, self.w1.T, out=h1)
        h1 += self.b1  # z1
        np.greater(h1, 0, out=d1)
        d1 *= masks[0]
        h1 *= d1
        np.matmul(h1, self.w2.T, out=h2)
        h2 += self.b2  # z2
        np.greater(h2, 0, out=d2)
        d2 *= masks[1]
        h2 *= d2
        q = np.matmul(h2, self.w3.T, out=buf["q"] if out is None else out)
        q += self.b3
        self._saved = (x, buf)
        return q

    def backward(self, dq: np.ndarray) -> None:
        """g = ∂L/∂θ of the last `forward`, given dq = ∂L/∂q."""
        x, buf = self._saved
        gw1, gb1, gw2, gb2, gw3, gb3 = self.grads
        ones, dz1, dz2 = buf["ones"], buf["dz1"], buf["dz2"]
        np.matmul(dq.T, buf["h2"], out=gw3)
        np.matmul(ones, dq, out=gb3[None])
        np.matmul(dq, self.w3, out=dz2)
        dz2 *= buf["d2"]
        np.matmul(dz2.T, buf["h1"], out=gw2)
        np.matmul(ones, dz2, out=gb2[None])
        np.matmul(dz2, self.w2, out=dz1)
        dz1 *= buf["d1"]
        np.matmul(dz1.T, x, out=gw1)
        np.matmul(ones, dz1, out=gb1[None])

    def step(self, dq: np.ndarray) -> None:
        """One gradient step: backward from dq, clipping, Adam (folded constants: class docstring)."""
        self.backward(dq)
        g, m, v, tmp, (beta1, beta2) = self.grad, self.m, self.v, self._tmp, self.betas
        if self.max_grad_norm:
            g *= min(1.0, self.max_grad_norm / (math.sqrt(float(np.dot(g, g))) + 1e-6))
        self.t += 1
        m *= beta1
        m += g
        v *= beta2
        np.multiply(g, g, out=tmp)
        v += tmp
        c = self.lr * (1 - beta1) / (1 - beta1 ** self.t)
        s = math.sqrt((1 - beta2) / (1 - beta2 ** self.t))
        np.sqrt(v, out=tmp)
        tmp *= s / c
        tmp += self.eps / c
        np.divide(m, tmp, out=tmp)
        self.theta -= tmp
