"""Fit the behaviour-cloned ELD user simulator: ELD's context -> ELD's next multimodal act.

A small MLP fit on the corpus replay's turns, split by the corpus's session split (train fits, val
stops early, test gives the reported metrics), with synthetic misunderstandings added to the
training rows. `BCUser` runs it in numpy (no torch at inference) and implements
`usermodel.UserPolicy`. The folder holds `model.safetensors`, `config.json` and `metrics.json`
(held-out metrics beside majority and bigram baselines); docs/ARCHITECTURE.md, "simulator".
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import hashlib
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd
import torch
from safetensors.numpy import load_file, save
from torch import nn

from corpus_tools.core.progress import progress_bar
from corpus_tools.core.config import Inventory, load_corpus_config, load_settings
from corpus_tools.core.errors import InputError
from corpus_tools.core.tables import (
    atomic_write_bytes,
    atomic_write_text,
    check_output_dir,
    read_tables,
    staged_dir,
    verify_dir,
)
from corpus_tools.corpus.split import load_or_make_split, session_splits, sessions_of
from corpus_tools.dialogue.features import FeatureLayout, user_heads
from corpus_tools.dialogue.replay import replay_corpus
from corpus_tools.simulator.misunderstand import TARGET_COLUMNS, synthesize
from corpus_tools.simulator.settings import SimulatorConfig
from corpus_tools.simulator.usermodel import (
    N_PATTERNS,
    N_REFERENCES,
    SLOT_PATTERNS,
    UserPolicy,
    pattern_codes,
    reference_codes,
)

log = logging.getLogger(__name__)

WEIGHTS_FILE, CONFIG_FILE, METRICS_FILE = "model.safetensors", "config.json", "metrics.json"
OUTPUT_FILES = (WEIGHTS_FILE, CONFIG_FILE, METRICS_FILE)
STAGE = "fit-simulator"
#: The model's heads: the DA, the reference given the DA (slot pattern x pointing), ELD's H-O act.
HEADS = ("da", "reference", "ho")
#: 2: one reference head given the DA (1 had slot Bernoullis and pointing independent of the DA).
FORMAT = 2


def head_sizes(heads: dict[str, tuple[str, ...] | list[str]]) -> dict[str, int]:
    """Logits per model head for the labels `user_heads` gives: the reference head has one per
    (DA label, slot pattern, pointing class)."""
    return {"da": len(heads["da"]), "reference": len(heads["da"]) * N_REFERENCES, "ho": len(heads["ho"])}


def inventory_hash(inventory: Inventory) -> str:
    """sha256 of the inventory's canonical JSON (a model only fits the inventory it was fit on)."""
    text = json.dumps(dataclasses.asdict(inventory), sort_keys=True, default=list)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def inventory_differences(a: Inventory, b: Inventory) -> list[str]:
    """The fields in which two inventories differ in meaning (a synonym list left empty, as a YAML
    file leaves it out, is the same as no entry)."""
    def meaning(inv: Inventory) -> dict[str, Any]:
        data = dataclasses.asdict(inv)
        data["synonyms"] = {k: tuple(v) for k, v in sorted(inv.synonyms.items()) if v}
        return data

    ma, mb = meaning(a), meaning(b)
    return [k for k in ma if ma[k] != mb[k]]


def inventory_from_dict(data: dict[str, Any]) -> Inventory:
    """The Inventory stored in a config.json (lists back to tuples)."""
    return Inventory(**{k: ({s: tuple(v) for s, v in val.items()} if k == "synonyms" else tuple(val))
                        for k, val in data.items()})


# --------------------------------------------------------------------------- data

class Targets(NamedTuple):
    """Head targets of n rows: da [n] int, slots [n, 3] float (0/1), point [n] int, ho [n] int."""

    da: np.ndarray
    slots: np.ndarray
    point: np.ndarray
    ho: np.ndarray


def to_arrays(rows: pd.DataFrame, n_features: int) -> tuple[np.ndarray, Targets]:
    """Features [n, F] float32 and head targets of replay rows (or synthetic rows)."""
    x = np.stack(rows["features"].to_numpy()).astype(np.float32) if len(rows) else np.zeros((0, n_features),
                                                                                            np.float32)
    slots = rows[["y_type", "y_attribute", "y_location"]].to_numpy(dtype=np.float32).reshape(-1, 3)
    return x, Targets(rows["y_da"].to_numpy(np.int64), slots, rows["y_point"].to_numpy(np.int64),
                      rows["y_ho"].to_numpy(np.int64))


class Split(NamedTuple):
    """Session ids: training, validation (early stopping), held-out (reported metrics, fidelity)."""

    train: list[str]
    val: list[str]
    heldout: list[str]


def split_sessions(splits: pd.DataFrame, session_ids: list[str], source: object = "tables") -> Split:
    """The replay's sessions by the corpus's session split: train, val (early stopping), test (held out)."""
    present = set(session_ids)
    split = Split(*(sorted(sessions_of(splits, name) & present) for name in ("train", "val", "test")))
    if not all(split):
        raise InputError(source, f"the session split leaves an empty part among the replayed sessions "
                                 f"(train {len(split.train)}, val {len(split.val)}, test {len(split.heldout)})")
    return split




# --------------------------------------------------------------------------- numpy inference

def _softmax(z: np.ndarray) -> np.ndarray:
    e = np.exp(z - z.max(axis=1, keepdims=True))
    e /= e.sum(axis=1, keepdims=True)
    return e


class BCUser:
    """The behaviour-cloned ELD as a `UserPolicy`: the MLP evaluated with numpy.

    Matrix products run in float32 (the weights' precision; 3-4x faster than float64 on a
    batch of 1024); softmax / sigmoid and the returned probabilities are float64 like RuleUser's.
    """

    def __init__(self, weights: dict[str, np.ndarray], head_sizes: dict[str, int], layout: FeatureLayout) -> None:
        n_layers = sum(1 for k in weights if k.startswith("trunk.") and k.endswith(".weight"))
        self._layers = [(np.ascontiguousarray(weights[f"trunk.{i}.weight"].T, np.float32),
                         np.asarray(weights[f"trunk.{i}.bias"], np.float32)) for i in range(n_layers)]
        self._out_w = np.ascontiguousarray(weights["out.weight"].T, np.float32)
        self._out_b = np.asarray(weights["out.bias"], np.float32)
        self.layout = layout
        self.inventory = layout.inventory
        self.head_sizes = dict(head_sizes)
        if self._layers[0][0].shape[0] != layout.size or self._out_w.shape[1] != sum(head_sizes.values()):
            raise ValueError("weights do not fit the feature layout and heads")
        bounds = np.cumsum([0] + [head_sizes[h] for h in HEADS])
        self._slices = {h: slice(int(bounds[i]), int(bounds[i + 1])) for i, h in enumerate(HEADS)}

    @classmethod
    def load(cls, model_dir: str | Path, inventory: Inventory | None = None) -> BCUser:
        """Load a `fit-simulator` folder; with `inventory`, check it is the one the model was fit on."""
        folder = Path(model_dir)
        cfg_path = folder / CONFIG_FILE
        try:
            cfg = json.loads(cfg_path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise InputError(folder, f"no {CONFIG_FILE}: not a simulator folder written by fit-simulator") from None
        except json.JSONDecodeError as exc:
            raise InputError(cfg_path, f"not valid JSON (line {exc.lineno})") from None
        if isinstance(cfg.get("format"), int) and cfg["format"] < FORMAT:
            raise InputError(cfg_path, f"a simulator of format {cfg['format']} (this version reads format {FORMAT}): "
                                       "fit it again (fit-simulator; in the pipeline: --forcerun fit_simulator)")
        if cfg.get("format") != FORMAT or "inventory" not in cfg:
            raise InputError(cfg_path, f"not a fit-simulator config of format {FORMAT}")
        inv = inventory_from_dict(cfg["inventory"])
        if inventory_hash(inv) != cfg.get("inventory_hash"):
            raise InputError(cfg_path, "the stored inventory does not match its inventory_hash (edited or damaged)")
        differs = inventory_differences(inventory, inv) if inventory is not None else []
        if differs:
            raise InputError(folder, f"the simulator was fit on another inventory (differs in {', '.join(differs)})")
        layout = FeatureLayout(inv)
        if list(layout.names) != cfg["features"]:
            raise InputError(cfg_path, "feature layout differs from this version's FeatureLayout")
        verify_dir(folder, STAGE, OUTPUT_FILES)
        try:
            weights = load_file(str(folder / WEIGHTS_FILE))
        except FileNotFoundError:
            raise InputError(folder, f"no {WEIGHTS_FILE}") from None
        except Exception as exc:  # safetensors raises its own error types for a corrupt file
            raise InputError(folder / WEIGHTS_FILE, f"unreadable weights ({exc.__class__.__name__})") from None
        if not all(np.isfinite(w).all() for w in weights.values()):
            raise InputError(folder / WEIGHTS_FILE, "weights hold NaN or infinite values")
        return cls(weights, head_sizes(cfg["heads"]), layout)

    def logits(self, features: np.ndarray) -> np.ndarray:
        """[B, sum of head sizes] output logits (float32)."""
        h = np.asarray(features, dtype=np.float32)
        for w, b in self._layers:
            h = h @ w
            h += b
            np.maximum(h, 0.0, out=h)
        z = h @ self._out_w
        z += self._out_b
        return z

    def probs(self, features: np.ndarray) -> dict[str, np.ndarray]:
        z = self.logits(features).astype(np.float64)
        s = self._slices
        out = {h: _softmax(z[:, s[h]]) for h in ("da", "ho")}
        n_da = out["da"].shape[1]
        out["reference"] = _softmax(z[:, s["reference"]].reshape(-1, N_REFERENCES)).reshape(len(z), n_da, -1)
        return out


# --------------------------------------------------------------------------- baselines

def _smoothed(keys: np.ndarray, y: np.ndarray, k: int, n_keys: int, alpha: float) -> np.ndarray:
    """[n_keys, k]: the distribution of y per key, smoothed towards y's marginal with weight alpha."""
    uni = (np.bincount(y, minlength=k) + alpha) / (len(y) + alpha * k)
    counts = np.zeros((n_keys, k))
    np.add.at(counts, (keys, y), 1.0)
    return (counts + alpha * uni) / (counts.sum(1, keepdims=True) + alpha)


class CountUser:
    """Smoothed frequency baseline as a `UserPolicy`: per head, the empirical distribution of the
    targets, conditional on HEL's previous act (`conditional=True`, the bigram baseline) or not
    (the majority baseline: its argmax is the majority class)."""

    def __init__(self, x: np.ndarray, y: Targets, head_sizes: dict[str, int], layout: FeatureLayout,
                 conditional: bool, smoothing: float) -> None:
        self.layout = layout
        self.conditional = conditional
        keys = self._keys(x)
        n_keys = layout.slices["hel_last"].stop - layout.slices["hel_last"].start
        self._tables: dict[str, np.ndarray] = {}
        for head in ("da", "ho"):
            self._tables[head] = self._table(keys, getattr(y, head), head_sizes[head], n_keys, smoothing)
        n_da = head_sizes["da"]  # the reference always given the DA (and the key, if conditional)
        reference = _smoothed(keys * n_da + y.da, reference_codes(y.slots, y.point), N_REFERENCES,
                              (n_keys if conditional else 1) * n_da, smoothing)
        self._tables["reference"] = reference.reshape(-1, n_da, N_REFERENCES)

    def _keys(self, x: np.ndarray) -> np.ndarray:
        if not self.conditional:
            return np.zeros(len(x), np.int64)
        return x[:, self.layout.slices["hel_last"]].argmax(1)

    def _table(self, keys: np.ndarray, y: np.ndarray, k: int, n_keys: int, alpha: float) -> np.ndarray:
        if not self.conditional:
            return ((np.bincount(y, minlength=k) + alpha) / (len(y) + alpha * k))[None, :]
        return _smoothed(keys, y, k, n_keys, alpha)

    def probs(self, features: np.ndarray) -> dict[str, np.ndarray]:
        keys = self._keys(features)
        return {h: t[keys] for h, t in self._tables.items()}


# --------------------------------------------------------------------------- scoring

def score(policy: UserPolicy, x: np.ndarray, y: Targets) -> dict[str, Any]:
    """Accuracy (argmax) and mean log-likelihood (nats) per model head; `move` accuracy needs every
    head right. The reference head is scored given the true DA, whole and as its two marginals:
    the slot pattern (`slots`: per slot and whole) and the pointing (`point`)."""
    p = policy.probs(x)
    rows = np.arange(len(x))
    out: dict[str, Any] = {}
    right = np.ones(len(x), bool)

    def categorical(name: str, probs: np.ndarray, target: np.ndarray) -> np.ndarray:
        hit = probs.argmax(1) == target
        ll = np.log(np.clip(probs[rows, target], 1e-12, None))
        out[name] = {"accuracy": float(hit.mean()), "log_likelihood": float(ll.mean())}
        return hit

    for head in ("da", "ho"):
        right &= categorical(head, p[head], getattr(y, head))
    given_da = p["reference"][rows, y.da]  # [n, N_REFERENCES]
    right &= categorical("reference", given_da, reference_codes(y.slots, y.point))
    by_point = given_da.reshape(len(x), -1, N_PATTERNS)  # [n, point, pattern]
    categorical("point", by_point.sum(2), y.point)
    pattern = by_point.sum(1)
    categorical("slots", pattern, pattern_codes(y.slots))
    bits = SLOT_PATTERNS[pattern.argmax(1)] == (y.slots > 0.5)
    out["slots"]["pattern_accuracy"] = out["slots"]["accuracy"]
    out["slots"]["accuracy"] = float(bits.mean())
    out["move_accuracy"] = float(right.mean())
    out["log_likelihood"] = float(sum(out[h]["log_likelihood"] for h in HEADS))
    return out


# --------------------------------------------------------------------------- torch model and training

class SimulatorNet(nn.Module):
    """Shared trunk (Linear + ReLU + Dropout per width) and one linear layer holding every head's logits."""

    def __init__(self, n_features: int, hidden: tuple[int, ...], n_out: int, dropout: float) -> None:
        super().__init__()
        widths = (n_features, *hidden)
        self.trunk = nn.ModuleList(nn.Linear(a, b) for a, b in zip(widths[:-1], widths[1:]))
        self.drop = nn.Dropout(dropout)
        self.out = nn.Linear(widths[-1], n_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for layer in self.trunk:
            x = self.drop(torch.relu(layer(x)))
        return self.out(x)


def export_weights(net: SimulatorNet) -> dict[str, np.ndarray]:
    """The net's parameters as float32 numpy arrays named trunk.<i>.weight/bias, out.weight/bias."""
    return {k: v.detach().cpu().numpy().astype(np.float32).copy() for k, v in net.state_dict().items()}


def _loss(logits: torch.Tensor, y: tuple[torch.Tensor, ...], slices: dict[str, slice]) -> torch.Tensor:
    """Sum of the heads' negative log-likelihoods; y = (da, reference code, ho), the reference head
    read at the true DA."""
    f = nn.functional
    da, reference, ho = y
    per_da = logits[:, slices["reference"]].reshape(len(da), -1, N_REFERENCES)[torch.arange(len(da)), da]
    return (f.cross_entropy(logits[:, slices["da"]], da) + f.cross_entropy(per_da, reference)
            + f.cross_entropy(logits[:, slices["ho"]], ho))


def train_net(x: np.ndarray, y: Targets, x_val: np.ndarray, y_val: Targets, head_sizes: dict[str, int],
              layout: FeatureLayout, cfg: SimulatorConfig,
              progress: bool = False) -> tuple[SimulatorNet, list[dict[str, float]], int]:
    """Adam with early stopping on the validation log-likelihood; returns (net, history, best_epoch)."""
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    net = SimulatorNet(x.shape[1], cfg.hidden, sum(head_sizes.values()), cfg.dropout)
    bounds = np.cumsum([0] + [head_sizes[h] for h in HEADS])
    slices = {h: slice(int(bounds[i]), int(bounds[i + 1])) for i, h in enumerate(HEADS)}
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    xt = torch.from_numpy(np.array(x, np.float32))
    yt = tuple(torch.from_numpy(np.array(a)) for a in (y.da, reference_codes(y.slots, y.point), y.ho))
    rng = np.random.default_rng(cfg.seed)
    best_ll, best_state, best_epoch, bad = -np.inf, copy.deepcopy(net.state_dict()), 0, 0
    history: list[dict[str, float]] = []
    for epoch in progress_bar(range(1, cfg.epochs + 1), desc="fit-simulator", unit="epoch", enabled=progress):
        net.train()
        perm = torch.from_numpy(rng.permutation(len(x)))
        total = 0.0
        for start in range(0, len(x), cfg.batch_size):
            idx = perm[start:start + cfg.batch_size]
            loss = _loss(net(xt[idx]), tuple(t[idx] for t in yt), slices)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        net.eval()
        val_ll = score(BCUser(export_weights(net), head_sizes, layout), x_val, y_val)["log_likelihood"]
        history.append({"epoch": epoch, "train_loss": total / len(x), "val_log_likelihood": val_ll})
        if val_ll > best_ll + cfg.min_delta:
            best_ll, best_state, best_epoch, bad = val_ll, copy.deepcopy(net.state_dict()), epoch, 0
        else:
            bad += 1
            if cfg.patience and bad >= cfg.patience:
                break
    net.load_state_dict(best_state)
    net.eval()
    return net, history, best_epoch


# --------------------------------------------------------------------------- the stage

@dataclass
class FitResult:
    """What `fit_simulator` saved: metrics, the numpy user and the torch net it came from."""

    metrics: dict[str, Any]
    user: BCUser
    net: SimulatorNet


def _json(data: Any) -> str:
    """Indented JSON; numpy scalars become Python numbers."""
    return json.dumps(data, indent=1, default=lambda o: o.item() if hasattr(o, "item") else list(o)) + "\n"


def fit_simulator(moves: pd.DataFrame, tasks: pd.DataFrame, out: str | Path, cfg: SimulatorConfig = SimulatorConfig(),
                  inventory: Inventory | None = None, source: object = "tables", progress: bool = False,
                  splits: pd.DataFrame | None = None) -> FitResult:
    """Replay, split, augment, train, score and save (docs/ARCHITECTURE.md, "simulator"). `splits`: the
    session split (default: `corpus.split.session_splits` of the moves table's sessions)."""
    start = time.perf_counter()
    out = check_output_dir(out, STAGE)
    inv = inventory or Inventory()
    layout = FeatureLayout(inv)
    heads = user_heads(inv)
    sizes = head_sizes(heads)
    rows = replay_corpus(moves, tasks, inv)
    if rows.empty:
        raise InputError(source, "the corpus replay gives no turns (no tasks with moves)")
    if splits is None:
        splits = session_splits(moves["session_id"].astype(str).unique().tolist(), source=source)
    split = split_sessions(splits, rows["session_id"].astype(str).tolist(), source)
    sid = rows["session_id"].astype(str)
    part = {name: rows[sid.isin(ids)].reset_index(drop=True) for name, ids in split._asdict().items()}
    aug = synthesize(part["train"], layout, cfg.misunderstanding_ratio, np.random.default_rng(cfg.seed))
    columns = ["session_id", "task_id", "turn", "features", *TARGET_COLUMNS]
    train_rows = pd.concat([part["train"][columns], aug.rows[columns]], ignore_index=True)
    x_tr, y_tr = to_arrays(train_rows, layout.size)
    x_val, y_val = to_arrays(part["val"], layout.size)
    x_ho, y_ho = to_arrays(part["heldout"], layout.size)
    net, history, best_epoch = train_net(x_tr, y_tr, x_val, y_val, sizes, layout, cfg, progress)
    weights = export_weights(net)
    user = BCUser(weights, sizes, layout)
    real = pd.concat([part["train"], part["val"]], ignore_index=True)
    x_real, y_real = to_arrays(real, layout.size)
    baselines = {"majority": CountUser(x_real, y_real, sizes, layout, False, cfg.smoothing),
                 "bigram": CountUser(x_real, y_real, sizes, layout, True, cfg.smoothing)}
    metrics = {
        "data": str(source),
        "heldout": {"model": score(user, x_ho, y_ho), **{k: score(b, x_ho, y_ho) for k, b in baselines.items()}},
        "validation": {"model": score(user, x_val, y_val)},
        "counts": {"train_turns": len(part["train"]), "val_turns": len(part["val"]),
                   "heldout_turns": len(part["heldout"]), "train_sessions": len(split.train),
                   "val_sessions": len(split.val), "heldout_sessions": len(split.heldout),
                   "synthetic_misunderstanding_rows": aug.counts["added"], "training_rows": len(train_rows)},
        "misunderstanding": aug.counts,
        "epochs": len(history), "best_epoch": best_epoch, "history": history,
        "wall_time_s": round(time.perf_counter() - start, 2),
    }
    config = {"format": FORMAT, "features": list(layout.names), "n_features": layout.size,
              "heads": {h: list(heads[h]) for h in heads},
              "head_kinds": {"da": "categorical", "ho": "categorical",
                             "reference": "categorical given the DA: slot pattern (type 1 + attribute 2 + "
                                          "location 4) + 8 * pointing class"},
              "hidden": list(cfg.hidden), "activation": "relu", "inventory": dataclasses.asdict(inv),
              "inventory_hash": inventory_hash(inv), "split": split._asdict(),
              "config": dataclasses.asdict(cfg)}
    with staged_dir(out, STAGE) as tmp:
        atomic_write_bytes(save(weights, metadata={"format": str(FORMAT)}), tmp / WEIGHTS_FILE)
        atomic_write_text(_json(config), tmp / CONFIG_FILE)
        atomic_write_text(_json(metrics), tmp / METRICS_FILE)
    return FitResult(metrics, user, net)


def run(args: argparse.Namespace) -> int:
    inventory, cfg = load_corpus_config(args.config).inventory, load_settings(SimulatorConfig, args)
    check_output_dir(args.out, STAGE)
    moves, tasks = read_tables(args.tables)
    splits = load_or_make_split(args.splits, moves["session_id"].astype(str).unique().tolist(), args.tables)
    result = fit_simulator(moves, tasks, args.out, cfg, inventory, source=args.tables, progress=True,
                           splits=splits)
    m = result.metrics
    ho = m["heldout"]
    log.info("fit-simulator: %d training rows (%d synthetic misunderstandings), %d epochs (best %d), %.1f s; "
             "held-out next-DA accuracy model %.3f / majority %.3f / bigram %.3f, log-likelihood model %.3f / "
             "majority %.3f / bigram %.3f -> %s", m["counts"]["training_rows"],
             m["counts"]["synthetic_misunderstanding_rows"], m["epochs"], m["best_epoch"], m["wall_time_s"],
             ho["model"]["da"]["accuracy"], ho["majority"]["da"]["accuracy"], ho["bigram"]["da"]["accuracy"],
             ho["model"]["log_likelihood"], ho["majority"]["log_likelihood"], ho["bigram"]["log_likelihood"],
             args.out)
    return 0
