"""Numba kernels of the run file: the per-step checksum of a field, fused with the test that
its floats are finite.

The checksum (`step_hash`) is 64 bits over an array's bytes, read as little-endian 64-bit
words in eight lanes, each lane a chain of h <- (h xor w) * P with P odd, so that each step
of a lane is a bijection: any change confined to one word changes the result for certain,
and any other change escapes with probability about 2^-64. It is an error check, not a
cryptographic digest (`RunFile.digest` is the SHA-256 of the content).
"""
from __future__ import annotations

import numpy as np
from numba import njit

_P = np.uint64(0x100000001B3)  # the 64-bit FNV prime (odd)
_SEEDS = np.array([0xCBF29CE484222325 ^ (k * 0x9E3779B97F4A7C15 & 0xFFFFFFFFFFFFFFFF)
                   for k in range(8)], dtype=np.uint64)
_EXP = np.uint64(0x7FF0000000000000)  # the exponent bits of a float64


@njit(cache=True)
def _hash_words(words, tail, n_bytes, seeds, prime, floats, exp):
    """(checksum, whether some word, read as a float64, is not finite) of the words and
    tail bytes; the second only when `floats`."""
    h = seeds.copy()
    n = words.size
    nonfinite = np.uint64(0)
    i = 0
    while i + 8 <= n:
        for k in range(8):
            w = words[i + k]
            nonfinite |= np.uint64((w & exp) == exp)
            h[k] = (h[k] ^ w) * prime
        i += 8
    while i < n:
        w = words[i]
        nonfinite |= np.uint64((w & exp) == exp)
        h[0] = (h[0] ^ w) * prime
        i += 1
    last = np.uint64(0)
    for k in range(tail.size):
        last |= np.uint64(tail[k]) << np.uint64(8 * k)
    h[1] = (h[1] ^ last) * prime
    out = np.uint64(n_bytes) * prime ^ h[0]
    for k in range(1, 8):
        s = np.uint64(8 * k)
        out ^= (h[k] << s) | (h[k] >> (np.uint64(64) - s))
    return out, floats and nonfinite != 0


def _little(arr) -> np.ndarray:
    """`arr` as a C-contiguous little-endian array (a copy only when it is not one)."""
    a = np.ascontiguousarray(arr)
    return a.astype(a.dtype.newbyteorder("<")) if a.dtype.byteorder == ">" else a


def step_hash(arr: np.ndarray, floats: bool = False) -> tuple[int, int]:
    """The checksum of `arr`'s bytes (C order, little-endian) and, when `floats` (a float64
    array), the flat index of its first non-finite value (-1 when all are finite)."""
    a = _little(arr)
    raw = a.reshape(-1).view(np.uint8)
    n8 = raw.size // 8
    words = raw[: 8 * n8].view(np.uint64)
    floats = bool(floats) and a.dtype == np.float64
    h, nonfinite = _hash_words(words, raw[8 * n8:], raw.size, _SEEDS, _P, floats, _EXP)
    bad = int(np.flatnonzero(~np.isfinite(a.reshape(-1)))[0]) if nonfinite else -1
    return int(h), bad


@njit(cache=True)
def _hash_rows(words, n_bytes, seeds, prime, floats, exp, out, nonfinite):
    """`_hash_words` of each row of words (m, w) into out (m,); nonfinite (m,) flags."""
    empty = np.zeros(0, np.uint8)
    for r in range(words.shape[0]):
        h, bad = _hash_words(words[r], empty, n_bytes, seeds, prime, floats, exp)
        out[r] = h
        nonfinite[r] = bad


def row_hashes(arr: np.ndarray, floats: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """`step_hash` of each row arr[r] (the steps of a per-step dataset), as (m,) uint64, and
    (m,) bool flags of rows with a non-finite float64 when `floats`."""
    a = _little(arr)
    m = a.shape[0] if a.ndim else 1
    row = a.itemsize * (a.size // m if m else 0)
    out = np.zeros(m, np.uint64)
    flags = np.zeros(m, np.bool_)
    floats = bool(floats) and a.dtype == np.float64
    if m and row % 8 == 0 and row:
        words = a.reshape(m, -1).view(np.uint8).view(np.uint64).reshape(m, row // 8)
        _hash_rows(words, row, _SEEDS, _P, floats, _EXP, out, flags)
    else:
        for r in range(m):
            h, bad = step_hash(a[r], floats)
            out[r], flags[r] = h, bad >= 0
    return out, flags
