"""Perception noise on ELD's acts, and the perception conditions the evaluation reports.

`PerceptionNoise` applies the user study's error rates (serious speech-recognition errors, wrong
DAs, wrong pointing), in a single-value and a batched form that choose alike for the same
uniforms; `NoisyPerception` is it as the env's perceive hook, `NoiseTally` counts what was
injected. The error module (MATCH -> MISMATCH in HEL's belief) is `dialogue.belief.inject`.
Details: docs/ARCHITECTURE.md, "env".
"""

from __future__ import annotations

import dataclasses
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, TypeVar

import numpy as np

from corpus_tools.core.config import Inventory
from corpus_tools.core.spec import Intent, IntentCodec, IntentCodes, other_index

if TYPE_CHECKING:
    from corpus_tools.env.config import EnvConfig

T = TypeVar("T")


def _other_batch(u: np.ndarray, n_values: int, excluded: np.ndarray) -> np.ndarray:
    """Vectorised `other_index`."""
    k = (u * (n_values - 1)).astype(np.int64)
    return k + (k >= excluded)


#: Columns of the uniforms one perception-noise draw consumes, in order.
NOISE_UNIFORMS = ("ssre", "ssre_da", "drop_type", "value_type", "drop_attribute", "value_attribute",
                  "drop_location", "value_location", "wrong_da", "wrong_da_value",
                  "wrong_point", "wrong_point_value")
N_NOISE_UNIFORMS = len(NOISE_UNIFORMS)


class PerceptionNoise:
    """SSRE / wrong-DA / wrong-pointing corruption of ELD's acts; a `perceive` hook.

    Defaults are the seed's user-study rates (6.4 % SSRE, 15.1 % wrong DA, 13.6 %
    wrong pointing). `ssre_drop` is the share of slots an SSRE drops rather than
    garbles. `confusion[i, j]` (optional) weights perceiving tag j for clean tag i;
    the diagonal is ignored.
    """

    def __init__(self, inventory: Inventory | None = None, ssre: float = 0.064, wrong_da: float = 0.151,
                 wrong_point: float = 0.136, ssre_drop: float = 0.5, confusion: np.ndarray | None = None,
                 seed: int | None = None) -> None:
        for name, rate in (("ssre", ssre), ("wrong_da", wrong_da), ("wrong_point", wrong_point),
                           ("ssre_drop", ssre_drop)):
            if not 0.0 <= rate <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {rate}")
        self.inventory = inventory or Inventory()
        self.codec = IntentCodec(self.inventory)
        self.ssre, self.wrong_da, self.wrong_point, self.ssre_drop = ssre, wrong_da, wrong_point, ssre_drop
        self.rng = np.random.default_rng(seed)
        self._cum, self._last = self._confusion_table(confusion)
        self._cum_rows = [list(row) for row in self._cum] if self._cum is not None else None
        inv = self.inventory
        self._index = {"da": {t: i for i, t in enumerate(inv.da_tags)},
                       "type": {t: i for i, t in enumerate(inv.types)},
                       "attribute": {a: i for i, a in enumerate(inv.attributes)},
                       "location": {loc: i for i, loc in enumerate(inv.locations)},
                       "object": {o: i for i, o in enumerate(inv.objects)}}

    @property
    def active(self) -> bool:
        return self.ssre > 0 or self.wrong_da > 0 or self.wrong_point > 0

    def _confusion_table(self, confusion: np.ndarray | None) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Cumulative off-diagonal rows and each row's last positive column."""
        if confusion is None:
            return None, None
        n = len(self.inventory.da_tags)
        m = np.array(confusion, dtype=np.float64)
        if m.shape != (n, n) or (m < 0).any():
            raise ValueError(f"confusion matrix must be a non-negative {n}x{n} array")
        np.fill_diagonal(m, 0.0)
        empty = m.sum(axis=1) == 0
        m[empty] = 1.0
        m[empty, np.flatnonzero(empty)] = 0.0
        m /= m.sum(axis=1, keepdims=True)
        last = np.array([np.flatnonzero(row > 0)[-1] for row in m])
        return np.cumsum(m, axis=1), last

    # ----------------------------------------------------------------- single intents
    def _other(self, value: str | None, kind: str, values: Sequence[str], u: float) -> str | None:
        return None if value is None else values[other_index(u, len(values), self._index[kind][value])]

    def _garble(self, value: str | None, kind: str, values: Sequence[str], u_drop: float, u_value: float):
        if value is None or u_drop < self.ssre_drop:
            return None
        return self._other(value, kind, values, u_value)

    def _confused_da(self, da: str, u: float) -> str:
        tags = self.inventory.da_tags
        i = self._index["da"][da]
        if self._cum_rows is None:
            return tags[other_index(u, len(tags), i)]
        row = self._cum_rows[i]
        return tags[min(bisect_right(row, u * row[-1]), int(self._last[i]))]

    def corrupt_u(self, intent: Intent, u: Sequence[float]) -> Intent:
        """Perceived version of `intent` from N_NOISE_UNIFORMS uniforms (order NOISE_UNIFORMS)."""
        inv = self.inventory
        da, type_, attr, loc, obj, point = (intent.da, intent.type, intent.attribute, intent.location,
                                            intent.object, intent.point_target)
        if da is not None:
            if u[0] < self.ssre:
                da = self._other(da, "da", inv.da_tags, u[1])
                type_ = self._garble(type_, "type", inv.types, u[2], u[3])
                attr = self._garble(attr, "attribute", inv.attributes, u[4], u[5])
                loc = self._garble(loc, "location", inv.locations, u[6], u[7])
                if obj is not None:
                    obj = inv.object_id(attr, type_) if type_ is not None and attr is not None else None
            elif u[8] < self.wrong_da:
                da = self._confused_da(da, u[9])
        if point is not None and u[10] < self.wrong_point:
            if point in self._index["location"]:
                point = self._other(point, "location", inv.locations, u[11])
            else:
                point = self._other(point, "object", inv.objects, u[11])
        return Intent(da=da, type=type_, attribute=attr, location=loc, object=obj,
                      point_target=point, ho_action=intent.ho_action)

    def corrupt(self, intent: Intent, rng: np.random.Generator | None = None) -> tuple[Intent, Intent]:
        """(clean, perceived)."""
        u = (rng or self.rng).random(N_NOISE_UNIFORMS).tolist()
        return intent, self.corrupt_u(intent, u)

    def __call__(self, intent: Intent, rng: np.random.Generator | None = None) -> Intent:
        return self.corrupt(intent, rng)[1]

    # ----------------------------------------------------------------- batches of codes
    def _garble_batch(self, value: np.ndarray, n: int, u_drop: np.ndarray, u_value: np.ndarray) -> np.ndarray:
        return np.where((value >= 0) & (u_drop >= self.ssre_drop), _other_batch(u_value, n, value), -1)

    def _confused_batch(self, da: np.ndarray, u: np.ndarray) -> np.ndarray:
        n = self.codec.n_da
        if self._cum is None:
            return _other_batch(u, n, da)
        safe = np.maximum(da, 0)
        rows = self._cum[safe]
        idx = (rows <= (u * rows[:, -1])[:, None]).sum(axis=1)
        return np.minimum(idx, self._last[safe])

    def corrupt_batch(self, codes: IntentCodes, u: np.ndarray) -> IntentCodes:
        """Perceived codes for a batch; u [B, N_NOISE_UNIFORMS] (same choices as `corrupt_u`).
        Each kind of corruption is computed on the rows that drew it only, and a field no row
        changes is returned as it came: the very array of `codes`, so a caller that edits the
        perceived codes in place must copy them first (the env writes both into its own buffers)."""
        c = self.codec
        da, t, a, loc, obj, point, ho = codes
        if not ((u[:, 0] < self.ssre) | (u[:, 8] < self.wrong_da) | (u[:, 10] < self.wrong_point)).any():
            return codes  # no corruption drawn for any act (most turns of a small batch)
        speech = da >= 0
        ssre = speech & (u[:, 0] < self.ssre)
        wrong_da = speech & ~ssre & (u[:, 8] < self.wrong_da)
        wrong_point = (point >= 0) & (u[:, 10] < self.wrong_point)
        rows = np.flatnonzero(ssre)
        if len(rows):
            da, t, a, loc, obj = (x.copy() for x in (da, t, a, loc, obj))
            ur = u[rows]
            t[rows] = t_r = self._garble_batch(t[rows], c.n_types, ur[:, 2], ur[:, 3])
            a[rows] = a_r = self._garble_batch(a[rows], c.n_attrs, ur[:, 4], ur[:, 5])
            loc[rows] = self._garble_batch(loc[rows], c.n_locs, ur[:, 6], ur[:, 7])
            obj[rows] = np.where((obj[rows] >= 0) & (t_r >= 0) & (a_r >= 0), c.object_code(t_r, a_r), -1)
            da[rows] = _other_batch(ur[:, 1], c.n_da, da[rows])
        rows = np.flatnonzero(wrong_da)
        if len(rows):
            da = da.copy() if da is codes.da else da
            da[rows] = self._confused_batch(da[rows], u[rows, 9])
        rows = np.flatnonzero(wrong_point)
        if len(rows):
            point = point.copy()
            p, u_value = point[rows], u[rows, 11]
            point[rows] = np.where(p < c.n_locs, _other_batch(u_value, c.n_locs, p),
                                   c.n_locs + _other_batch(u_value, c.n_objects, p - c.n_locs))
        return IntentCodes(da, t, a, loc, obj, point, ho)

    def corrupt_batch_rng(self, codes: IntentCodes, rng: np.random.Generator | None = None
                          ) -> tuple[IntentCodes, IntentCodes]:
        """(clean, perceived) for a batch, uniforms drawn from `rng` (or the component's own); the
        two share the arrays of the fields that no row changed (`corrupt_batch`)."""
        u = (rng or self.rng).random((len(codes.da), N_NOISE_UNIFORMS))
        return codes, self.corrupt_batch(codes, u)


_USER_STUDY = PerceptionNoise()


#: Perception-noise presets: (ssre, wrong_da, wrong_point). "user-study" = the seed's measured rates
#: (PerceptionNoise's defaults: 6.4 % SSRE, 15.1 % wrong DAs, 13.6 % wrong pointing).
NOISE_PRESETS: dict[str, tuple[float, float, float]] = {
    "none": (0.0, 0.0, 0.0),
    "user-study": (_USER_STUDY.ssre, _USER_STUDY.wrong_da, _USER_STUDY.wrong_point),
}


NOISE_KINDS = ("ssre", "wrong_da", "wrong_pointing")


def injected_kinds(flags: Sequence[np.ndarray] | None, row: int) -> tuple[str, ...]:
    """The NOISE_KINDS whose flags (`NoisyPerception.last_flags`: ssre, wrong_da, wrong_point) are
    set in `row`; () for no flags (no act was perceived)."""
    if flags is None:
        return ()
    return tuple(k for k, f in zip(NOISE_KINDS, flags, strict=True) if f[row])


_U_SSRE, _U_WRONG_DA, _U_WRONG_POINT = (NOISE_UNIFORMS.index(k) for k in ("ssre", "wrong_da", "wrong_point"))


def with_noise(config: EnvConfig, preset: str) -> EnvConfig:
    """`config` with the perception-noise rates of `preset` (a NOISE_PRESETS key)."""
    ssre, wrong_da, wrong_point = NOISE_PRESETS[preset]
    return dataclasses.replace(config, ssre=ssre, wrong_da=wrong_da, wrong_point=wrong_point)


@dataclass
class NoiseTally:
    """How many ELD acts could be corrupted, and how many were, per noise kind.

    SSRE and wrong-DA rates are per speech act (an act with a DA); as in
    `PerceptionNoise`, a wrong DA is drawn only for acts without an SSRE, so
    `wrong_da_rate` is over those. The wrong-pointing rate is per pointing act.
    """

    speech: int = 0
    ssre: int = 0
    wrong_da: int = 0
    pointing: int = 0
    wrong_point: int = 0

    def add(self, speech: np.ndarray, ssre: np.ndarray, wrong_da: np.ndarray, pointing: np.ndarray,
            wrong_point: np.ndarray) -> None:
        self.speech += int(speech.sum())
        self.ssre += int(ssre.sum())
        self.wrong_da += int(wrong_da.sum())
        self.pointing += int(pointing.sum())
        self.wrong_point += int(wrong_point.sum())

    def rates(self) -> dict[str, float]:
        def ratio(a: int, b: int) -> float:
            return a / b if b else float("nan")

        return {"ssre_rate": ratio(self.ssre, self.speech),
                "wrong_da_rate": ratio(self.wrong_da, self.speech - self.ssre),
                "wrong_point_rate": ratio(self.wrong_point, self.pointing)}


class NoisyPerception:
    """A perceive hook for either environment: `PerceptionNoise` with the kinds applied kept.

    `single` is FindTaskEnv's hook (Intent), `batch` BatchedFindTaskEnv's (IntentCodes).
    Uniforms come from the generator the environment passes (seeded by its reset).
    After each call `last_kinds` (single) or `last_flags` (batch: ssre, wrong_da,
    wrong_point boolean arrays) say what was injected; `tally` accumulates the counts.
    """

    def __init__(self, noise: PerceptionNoise) -> None:
        self.noise = noise
        self.codec = noise.codec
        self.tally = NoiseTally()
        self.last_kinds: tuple[str, ...] = ()
        self.last_flags: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    @classmethod
    def from_config(cls, config: EnvConfig, inventory: Inventory) -> NoisyPerception:
        return cls(PerceptionNoise(inventory, ssre=config.ssre, wrong_da=config.wrong_da,
                                   wrong_point=config.wrong_point))

    def _flags(self, da: np.ndarray, point: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, ...]:
        n = self.noise
        speech = da >= 0
        pointing = point >= 0
        ssre = speech & (u[:, _U_SSRE] < n.ssre)
        wrong_da = speech & ~ssre & (u[:, _U_WRONG_DA] < n.wrong_da)
        wrong_point = pointing & (u[:, _U_WRONG_POINT] < n.wrong_point)
        self.tally.add(speech, ssre, wrong_da, pointing, wrong_point)
        return ssre, wrong_da, wrong_point

    def batch(self, clean: IntentCodes, rng: np.random.Generator) -> IntentCodes:
        u = rng.random((len(clean.da), N_NOISE_UNIFORMS))
        self.last_flags = self._flags(clean.da, clean.point, u)
        return self.noise.corrupt_batch(clean, u)

    def single(self, clean: Intent, rng: np.random.Generator) -> Intent:
        u = rng.random((1, N_NOISE_UNIFORMS))
        codes = self.codec.encode(clean)
        flags = self._flags(np.array([codes[0]]), np.array([codes[5]]), u)
        self.last_kinds = injected_kinds(flags, 0)
        return self.noise.corrupt_u(clean, u[0].tolist())
