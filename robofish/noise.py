"""One counter-based noise generator shared by every backend (numpy, numba, C).

A draw is a pure function of four keys: ``normal(seed, block_key, sample, k)`` is the k-th standard
normal of the block keyed ``block_key`` at its sample index ``sample`` for the member seeded
``seed``.  Nothing is carried from one draw to the next, so the generator's state is just the seeds
and the blocks' sample counters (which the simulator keeps anyway), and a batch member, a restored
state or a native FMU draw the same numbers without sharing a stream.

The algorithm (the same in all three forms below):

1. chain the keys through the SplitMix64 finaliser (Steele, Lea & Flood, "Fast splittable
   pseudorandom number generators", OOPSLA 2014; the ``mix64`` variant 13 of D. Stafford), a
   bijection of 64-bit words: ``h = mix(seed + γ); h = mix((h ^ block_key) + γ);
   h = mix((h ^ sample) + γ); h = mix((h ^ k) + γ)`` with γ = 0x9E3779B97F4A7C15 (the golden ratio);
2. two words ``r1 = mix(h + γ)``, ``r2 = mix(h + 2γ)`` (two SplitMix64 outputs from state h);
3. two uniforms from their top 53 bits, ``u1 = 1 - (r1 >> 11) / 2^53`` in (0, 1] (the log stays
   finite) and ``u2 = (r2 >> 11) / 2^53`` in [0, 1); both are exact in float64, so no backend rounds;
4. Box-Muller, cosine branch only: ``sqrt(-2 ln u1) cos(2π u2)``.

All arithmetic on the words is modulo 2^64.  ``block_key(name)`` is FNV-1a 64 of the block's UTF-8
name, so keys are the same in every process and on every machine (Python's ``hash()`` is salted).
"""
from __future__ import annotations

import math

import numpy as np

from .framework import kernel_helper as register_jitable  # numba's, once numba is imported

GAMMA = 0x9E3779B97F4A7C15  # 2^64 / golden ratio, SplitMix64's increment
MIX1, MIX2 = 0xBF58476D1CE4E5B9, 0x94D049BB133111EB
TWO_PI = 2.0 * math.pi
_M64 = (1 << 64) - 1
_FNV_OFFSET, _FNV_PRIME = 0xCBF29CE484222325, 0x100000001B3


def block_key(name: str) -> int:
    """FNV-1a 64 of the UTF-8 block name: a stable uint64 key (same in every process)."""
    h = _FNV_OFFSET
    for byte in name.encode("utf-8"):
        h = ((h ^ byte) * _FNV_PRIME) & _M64
    return h


def member_seeds(seed: int, n: int) -> np.ndarray:
    """The seeds of a batch of n members made with ``seed``: member b uses seed + b (modulo 2^64),
    so member b of a batch draws exactly what a single run with seed + b draws."""
    with np.errstate(over="ignore"):
        return np.uint64(int(seed) % (1 << 64)) + np.arange(n, dtype=np.uint64)


class Draws:
    """The ``rng`` argument of ``Block.update`` on the numpy path: one block's draws at one sample,
    for every member at once (``normal(k)`` is an (N,) array)."""

    __slots__ = ("seeds", "block_key", "sample")

    def __init__(self, seeds: np.ndarray, block_key: int, sample: int):
        self.seeds, self.block_key, self.sample = seeds, np.uint64(block_key), np.uint64(sample)

    def normal(self, k: int) -> np.ndarray:
        return normal(self.seeds, self.block_key, self.sample, np.uint64(k))


# ------------------------------------------------------------------ numpy (and numba) source
# One source for both: every constant is a uint64 so numba keeps integer arithmetic (it would
# promote uint64 op int64 to float64), and numpy arrays wrap silently on overflow.
_G, _C1, _C2 = np.uint64(GAMMA), np.uint64(MIX1), np.uint64(MIX2)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_INV_2_53 = 1.0 / 9007199254740992.0  # 2^-53


@register_jitable
def _mix(z):
    """SplitMix64 finaliser (mix64 variant 13): a bijection of 64-bit words."""
    z = (z ^ (z >> _S30)) * _C1
    z = (z ^ (z >> _S27)) * _C2
    return z ^ (z >> _S31)


@register_jitable
def _words(seed, block, sample, k):
    h = _mix(seed + _G)
    h = _mix((h ^ block) + _G)
    h = _mix((h ^ sample) + _G)
    h = _mix((h ^ k) + _G)
    return _mix(h + _G), _mix(h + _G + _G)


def _normal_kernel(seed, block, sample, k):
    r1, r2 = _words(seed, block, sample, k)
    u1 = 1.0 - (r1 >> _S11) * _INV_2_53
    u2 = (r2 >> _S11) * _INV_2_53
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(TWO_PI * u2)


def normal(seed, block_key, sample, k):
    """Standard normal draws, vectorised: any argument may be an array (broadcast together).

    Arguments are integers in [-2^63, 2^64), taken modulo 2^64 as uint64 words; the result is
    float64 with the broadcast shape (0-d for scalar arguments)."""
    args = [np.asarray(a) for a in (seed, block_key, sample, k)]
    shape = np.broadcast_shapes(*(a.shape for a in args))
    words = [np.atleast_1d(a if a.dtype == np.uint64 else a.astype(np.uint64)) for a in args]
    with np.errstate(over="ignore"):  # wrapping uint64 arithmetic is the algorithm
        return _normal_kernel(*words).reshape(shape)


def __getattr__(name):
    """``normal_nb``: the scalar form for compiled code, ``normal_nb(seed, block, sample, k)`` (all four
    np.uint64), compiled on first use (None without numba)."""
    if name == "normal_nb":
        from .framework import numba_module

        numba = numba_module()
        globals()["normal_nb"] = numba.njit(cache=True, inline="always")(_normal_kernel) if numba else None
        return globals()["normal_nb"]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# ------------------------------------------------------------------------------------ C source
C_SOURCE = f"""\
/* robofish counter-based noise (robofish/noise.py): SplitMix64 finaliser over the keys, two
   53-bit uniforms, Box-Muller (cosine branch).  Needs <stdint.h> and <math.h>. */
static uint64_t rf_mix64(uint64_t z) {{
    z = (z ^ (z >> 30)) * UINT64_C(0x{MIX1:016X});
    z = (z ^ (z >> 27)) * UINT64_C(0x{MIX2:016X});
    return z ^ (z >> 31);
}}

static double rf_normal(uint64_t seed, uint64_t block_key, uint64_t sample, uint64_t k) {{
    const uint64_t g = UINT64_C(0x{GAMMA:016X});
    uint64_t h = rf_mix64(seed + g);
    h = rf_mix64((h ^ block_key) + g);
    h = rf_mix64((h ^ sample) + g);
    h = rf_mix64((h ^ k) + g);
    uint64_t r1 = rf_mix64(h + g), r2 = rf_mix64(h + g + g);
    double u1 = 1.0 - (double)(r1 >> 11) * {_INV_2_53!r};
    double u2 = (double)(r2 >> 11) * {_INV_2_53!r};
    return sqrt(-2.0 * log(u1)) * cos({TWO_PI!r} * u2);
}}
"""
