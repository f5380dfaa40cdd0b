"""The counter-based noise generator: numpy, numba and the C source give the same numbers, the keys
are stable, and the draws are standard normal and uncorrelated across every key."""
import ctypes
import shutil
import subprocess

import numpy as np
import pytest

from robofish import noise

KEYS = dict(seed=np.arange(40, dtype=np.uint64)[:, None], block=noise.block_key("imu"),
            sample=np.arange(25, dtype=np.uint64)[None, :], k=7)


def reference_normal(seed, block, sample, k):
    """The algorithm once more in plain Python integers (no numpy wrapping), from its docstring."""
    m, g = (1 << 64) - 1, noise.GAMMA

    def mix(z):
        z = ((z ^ (z >> 30)) * noise.MIX1) & m
        z = ((z ^ (z >> 27)) * noise.MIX2) & m
        return z ^ (z >> 31)

    h = mix((seed + g) & m)
    for key in (block, sample, k):
        h = mix(((h ^ key) + g) & m)
    r1, r2 = mix((h + g) & m), mix((h + 2 * g) & m)
    u1, u2 = 1.0 - (r1 >> 11) / 2.0**53, (r2 >> 11) / 2.0**53
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


def test_block_key_is_fnv1a_64():
    assert noise.block_key("") == 0xCBF29CE484222325  # the FNV-1a 64 offset basis
    assert noise.block_key("a") == 0xAF63DC4C8601EC8C  # published test vector
    assert noise.block_key("foobar") == 0x85944171F73967E8
    assert noise.block_key("imu") != noise.block_key("imu2")


def test_numpy_form_matches_plain_integers_and_wraps_silently():
    with np.errstate(all="raise"):  # no overflow warning may escape
        z = noise.normal(KEYS["seed"], KEYS["block"], KEYS["sample"], KEYS["k"])
    assert z.shape == (40, 25) and z.dtype == np.float64
    for s, j in ((0, 0), (3, 17), (39, 24)):
        assert z[s, j] == reference_normal(s, KEYS["block"], j, 7)
    big = (1 << 64) - 5
    assert noise.normal(big, big, big, big) == reference_normal(big, big, big, big)
    assert noise.normal(-1, 0, 0, 0) == noise.normal((1 << 64) - 1, 0, 0, 0)  # seeds wrap modulo 2^64


def test_numba_form_matches_numpy():
    pytest.importorskip("numba")
    z = noise.normal(KEYS["seed"], KEYS["block"], KEYS["sample"], KEYS["k"])
    u = np.uint64
    for s in range(0, 40, 7):
        for j in range(0, 25, 6):
            zb = noise.normal_nb(u(s), u(KEYS["block"]), u(j), u(7))
            assert zb == pytest.approx(z[s, j], rel=1e-15, abs=0)


def test_c_source_matches_numpy(tmp_path):
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler")
    src = tmp_path / "rf_noise.c"
    src.write_text("#include <stdint.h>\n#include <math.h>\n" + noise.C_SOURCE
                   + "double rf_normal_export(uint64_t s, uint64_t b, uint64_t n, uint64_t k)"
                     " { return rf_normal(s, b, n, k); }\n", encoding="utf-8")
    lib = tmp_path / "rf_noise.so"
    subprocess.run([cc, "-O2", "-shared", "-fPIC", "-Wall", "-Werror", str(src), "-o", str(lib), "-lm"], check=True)
    f = ctypes.CDLL(str(lib)).rf_normal_export
    f.restype, f.argtypes = ctypes.c_double, [ctypes.c_uint64] * 4
    seeds = [0, 1, 2**63, 2**64 - 1]
    blocks = [noise.block_key(n) for n in ("imu", "pressure", "camera")]
    for s in seeds:
        for b in blocks:
            for n in (0, 1, 12345):
                z = noise.normal(np.uint64(s), np.uint64(b), n, np.arange(9))
                zc = [f(s, b, n, k) for k in range(9)]
                np.testing.assert_allclose(zc, z, rtol=1e-15, atol=0)


def test_draws_are_standard_normal_and_uncorrelated_across_every_key():
    n = 200_000
    rng_keys = np.arange(n, dtype=np.uint64)
    z = noise.normal(rng_keys, 11, 0, 0)  # across seeds
    se = 1 / np.sqrt(n)
    assert abs(z.mean()) < 4 * se
    assert z.std() == pytest.approx(1.0, abs=4 * np.sqrt(0.5 / n))
    assert np.mean(z < -1.959964) == pytest.approx(0.025, abs=4 * np.sqrt(0.025 * 0.975 / n))  # tails
    assert np.mean(np.abs(z) > 3.0) == pytest.approx(0.0026998, abs=4 * np.sqrt(0.0027 / n))
    base = dict(seed=rng_keys, block_key=11, sample=0, k=0)
    for key, other in (("k", 1), ("sample", 1), ("block_key", 12), ("seed", rng_keys + np.uint64(1))):
        w = noise.normal(**{**base, key: other})
        r = np.corrcoef(z, w)[0, 1]
        assert abs(r) < 4 * se, (key, r)
    # along a counter (one member's sample index) too: mean, std and lag-1 correlation
    s = noise.normal(5, noise.block_key("pressure"), np.arange(n, dtype=np.uint64), 0)
    assert abs(s.mean()) < 4 * se and s.std() == pytest.approx(1.0, abs=4 * np.sqrt(0.5 / n))
    assert abs(np.corrcoef(s[1:], s[:-1])[0, 1]) < 4 * se
