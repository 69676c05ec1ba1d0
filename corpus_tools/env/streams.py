"""Per-slot random streams for many seeds at once: numpy's `PCG64(SeedSequence(seed))` in arrays.

`PCGStreams` computes gymnasium's seeding (`seeding.np_random(seed)`) and the slots' episode keys
(`generator.integers(0, 2**63, dtype=np.int64)`) for a whole batch of seeds without building one
Generator per slot, bit for bit those of the generators (tests/test_env.py checks them against
numpy). The arithmetic: docs/ARCHITECTURE.md, "env".
"""

from __future__ import annotations

import secrets
from collections.abc import Sequence

import numpy as np
from gymnasium.utils import seeding

_M32 = np.uint64(0xFFFFFFFF)
# SeedSequence's hash constants (numpy/random/bit_generator.pyx), pool size 4.
_INIT_A, _MULT_A = 0x43B0D7E5, 0x931E8875
_INIT_B, _MULT_B = 0x8B51F9DD, 0x58F38DED
_MIX_MULT_L, _MIX_MULT_R = 0xCA01F9DD, 0x4973F715
_POOL = 4
#: PCG64's 128-bit LCG multiplier (PCG_DEFAULT_MULTIPLIER_128), as (high, low) 64-bit halves.
_MULT_HI, _MULT_LO = np.uint64(0x2360ED051FC65DA4), np.uint64(0x4385DF649FCCF645)


def _u32(x: int) -> np.uint32:
    return np.uint32(x & 0xFFFFFFFF)


def _hash_consts(init: int, mult: int, count: int) -> list[np.uint32]:
    """The running hash constant of `count` successive hashmix calls (it does not depend on the data)."""
    out, h = [], init
    for _ in range(count):
        out.append(_u32(h))
        h = (h * mult) & 0xFFFFFFFF
    return out


def _hashmix(value: np.ndarray, const: np.uint32, mult: int) -> np.ndarray:
    """SeedSequence's hashmix with the constant of this call (before its update)."""
    value = value ^ const
    value = value * _u32(int(const) * mult)
    return value ^ (value >> np.uint32(16))


def _mix(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    result = _u32(_MIX_MULT_L) * x - _u32(_MIX_MULT_R) * y
    return result ^ (result >> np.uint32(16))


# mix_entropy makes POOL hashmix calls, then POOL * (POOL - 1) more; generate_state 8 of its own.
_CONSTS_A = _hash_consts(_INIT_A, _MULT_A, _POOL + _POOL * (_POOL - 1))
_CONSTS_B = _hash_consts(_INIT_B, _MULT_B, 2 * _POOL)


def seed_words(seeds: Sequence[int]) -> np.ndarray:
    """[n, 4] uint32: each seed (an int in [0, 2**128)) as little-endian 32-bit words."""
    try:
        wide = np.asarray(seeds, dtype=np.uint64)
    except OverflowError:  # some seed >= 2**64: split in Python
        return np.array([[(s >> (32 * i)) & 0xFFFFFFFF for i in range(_POOL)] for s in seeds],
                        dtype=np.uint32).reshape(len(seeds), _POOL)
    words = np.zeros((len(seeds), _POOL), np.uint32)
    words[:, 0] = wide & _M32
    words[:, 1] = wide >> np.uint64(32)
    return words


def seed_states(seeds: Sequence[int]) -> np.ndarray:
    """[n, 4] uint64: `SeedSequence(seed).generate_state(4, np.uint64)` of each non-negative int
    seed; hashed in arrays below 2**128 (more entropy words take SeedSequence's longer path)."""
    if len(seeds) and max(seeds) >= 2**128:
        return np.stack([np.random.SeedSequence(s).generate_state(_POOL, np.uint64) for s in seeds])
    return _pool_state(seed_words(seeds))


def _pool_state(words: np.ndarray) -> np.ndarray:
    """`seed_states` of seeds given as `seed_words` (a seed's missing high words hash like zero
    words, so the 4-word form is exact)."""
    with np.errstate(over="ignore"):
        a = iter(_CONSTS_A)
        mixer = [_hashmix(words[:, i], next(a), _MULT_A) for i in range(_POOL)]
        for i_src in range(_POOL):
            for i_dst in range(_POOL):
                if i_src != i_dst:
                    mixer[i_dst] = _mix(mixer[i_dst], _hashmix(mixer[i_src], next(a), _MULT_A))
        state = np.empty((len(words), 2 * _POOL), np.uint32)
        for i, const in enumerate(_CONSTS_B):
            state[:, i] = _hashmix(mixer[i % _POOL], const, _MULT_B)
    # words (2k, 2k + 1) form uint64 k, low word first (generate_state's little-endian view)
    return state[:, 0::2].astype(np.uint64) | (state[:, 1::2].astype(np.uint64) << np.uint64(32))


def _mul_add(hi: np.ndarray, lo: np.ndarray, inc_hi: np.ndarray, inc_lo: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """(hi, lo) * M + inc modulo 2**128, on 64-bit halves (the 64 x 64 -> 128-bit product of the
    low halves from 32-bit pieces)."""
    a0, a1 = lo & _M32, lo >> np.uint64(32)
    b0, b1 = _MULT_LO & _M32, _MULT_LO >> np.uint64(32)
    p00, p01, p10 = a0 * b0, a0 * b1, a1 * b0
    mid = (p00 >> np.uint64(32)) + (p01 & _M32) + (p10 & _M32)
    low = (mid << np.uint64(32)) | (p00 & _M32)
    high = a1 * b1 + (p01 >> np.uint64(32)) + (p10 >> np.uint64(32)) + (mid >> np.uint64(32))
    high = high + lo * _MULT_HI + hi * _MULT_LO
    new_lo = low + inc_lo
    return high + inc_hi + (new_lo < low).astype(np.uint64), new_lo


class PCGStreams:
    """One PCG64 stream per slot, seeded like `np.random.Generator(PCG64(SeedSequence(seed)))`,
    all advanced in arrays. `keys(rows)` = each row's next `integers(0, 2**63, dtype=int64)`."""

    def __init__(self, seeds: Sequence[int | None]) -> None:
        checked = [secrets.randbits(128) if s is None else _checked(s) for s in seeds]
        s = seed_states(checked)
        one = np.uint64(1)
        self.inc_hi = (s[:, 2] << one) | (s[:, 3] >> np.uint64(63))
        self.inc_lo = (s[:, 3] << one) | one
        zero = np.zeros(len(checked), np.uint64)
        hi, lo = _mul_add(zero, zero, self.inc_hi, self.inc_lo)
        lo2 = lo + s[:, 1]
        hi = hi + s[:, 0] + (lo2 < lo).astype(np.uint64)
        self.hi, self.lo = _mul_add(hi, lo2, self.inc_hi, self.inc_lo)

    def next64(self, rows: np.ndarray) -> np.ndarray:
        """The next 64-bit output of each stream in `rows` (distinct rows), advancing them."""
        hi, lo = _mul_add(self.hi[rows], self.lo[rows], self.inc_hi[rows], self.inc_lo[rows])
        self.hi[rows], self.lo[rows] = hi, lo
        value = hi ^ lo
        rot = hi >> np.uint64(58)
        return (value >> rot) | (value << ((np.uint64(64) - rot) & np.uint64(63)))

    def keys(self, rows: np.ndarray) -> np.ndarray:
        """uint64 keys in [0, 2**63): `integers(0, 2**63, dtype=np.int64)` of each row's generator."""
        return self.next64(rows) >> np.uint64(1)


def _checked(seed: object) -> int:
    """The seed if gymnasium accepts it (a non-negative int); gymnasium's error otherwise."""
    if not (isinstance(seed, int) and seed >= 0):
        seeding.np_random(seed)  # type: ignore[arg-type]  # raises gymnasium's error for this seed
    return seed  # type: ignore[return-value]
