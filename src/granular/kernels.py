"""Numba kernels of the run file: the per-step checksum of a field, fused with the test that
its floats are finite.

The checksum (`step_hash`, ``gemlab-h64-2``) is 64 bits over an array's bytes, read as
little-endian 32-bit words dealt in turn to 64 lanes, each lane a chain of
h <- (h xor w) * P with P odd, so that each step of a lane is a bijection. Lanes 2j and 2j+1
(the two halves of 64-bit word j of each 256-byte block) form one 64-bit value, and the 32
values are folded by rotation and xor with the byte count: any change confined to one 64-bit
word changes the result for certain, and any other change escapes with probability about
2^-64. The 64 lanes are what lets the compiler use the vector unit (4 bytes a lane, eight
lanes an instruction): 15 to 20 GB/s on this machine, three times the 8-lane 64-bit
chain of the first checksum (``gemlab-h64-1``, `step_hash(..., version=1)`), which files
written before it carry and readers still check. It is an error check, not a
cryptographic digest (`RunFile.digest` is the SHA-256 of the content).
"""
from __future__ import annotations

import numpy as np
from numba import njit

_P = np.uint64(0x100000001B3)  # the 64-bit FNV prime (odd)
_SEEDS = np.array([0xCBF29CE484222325 ^ (k * 0x9E3779B97F4A7C15 & 0xFFFFFFFFFFFFFFFF)
                   for k in range(8)], dtype=np.uint64)
_EXP = np.uint64(0x7FF0000000000000)  # the exponent bits of a float64
_NO_TAIL = np.zeros(0, np.uint8)
#: gemlab-h64-2: 64 lanes of 32 bits
_LANES = 64
_P32 = np.uint32(0x01000193)  # the 32-bit FNV prime (odd)
_SEEDS32 = np.array([(0x811C9DC5 ^ (k * 0x9E3779B9)) & 0xFFFFFFFF for k in range(_LANES)],
                    dtype=np.uint32)
_EXP32 = np.uint32(0x7FF00000)  # the exponent bits of a float64's high half
_CARRY32 = np.uint32(0x00100000)  # added to them, carries into bit 31 iff all are set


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


@njit(cache=True)
def _hash_lanes(words, tail, n_bytes, floats):
    """gemlab-h64-2 of 32-bit words and tail bytes: (checksum, whether some float64, read
    from the words in pairs, is not finite; only when `floats`)."""
    h = _SEEDS32.copy()
    seen = np.zeros(_LANES, np.uint32)  # bit 31 set: that lane met all exponent bits set
    n = words.size
    m = n // _LANES
    for r in range(m):  # whole blocks: the loop the compiler vectorizes
        base = r * _LANES
        for k in range(_LANES):
            w = words[base + k]
            h[k] = (h[k] ^ w) * _P32
            seen[k] |= (w & _EXP32) + _CARRY32
    for t in range(m * _LANES, n):
        k = t - m * _LANES
        w = words[t]
        h[k] = (h[k] ^ w) * _P32
        seen[k] |= (w & _EXP32) + _CARRY32
    last = np.uint32(0)
    for k in range(tail.size):
        last |= np.uint32(tail[k]) << np.uint32(8 * k)
    h[0] = (h[0] ^ last) * _P32
    out = np.uint64(n_bytes) * _P ^ (np.uint64(h[0]) | (np.uint64(h[1]) << np.uint64(32)))
    nonfinite = np.uint32(0)
    for j in range(1, _LANES // 2):
        v = np.uint64(h[2 * j]) | (np.uint64(h[2 * j + 1]) << np.uint64(32))
        s = np.uint64(j)
        out ^= (v << s) | (v >> (np.uint64(64) - s))
    for j in range(_LANES // 2):
        nonfinite |= seen[2 * j + 1] >> np.uint32(31)  # the high halves of float64s
    return out, floats and nonfinite != 0


@njit(cache=True)
def _first_outside(values, lower, upper):
    """The flat index of the first of `values` outside [lower, upper), or -1: one pass."""
    bad = False
    for i in range(values.size):  # the branch-free test vectorizes; the search is rare
        v = values[i]
        bad |= (v < lower) | (v >= upper)
    if not bad:
        return -1
    for i in range(values.size):
        if values[i] < lower or values[i] >= upper:
            return i
    return -1


def first_outside(arr: np.ndarray, lower: int, upper: int) -> int:
    """The flat index of the first value of integer array `arr` outside [lower, upper), or
    -1 when all are within."""
    a = np.ascontiguousarray(arr, dtype=np.int64).reshape(-1)  # a copy only if not int64
    return int(_first_outside(a, np.int64(lower), np.int64(upper))) if a.size else -1


def _little(arr) -> np.ndarray:
    """`arr` as a C-contiguous little-endian array (a copy only when it is not one)."""
    a = np.ascontiguousarray(arr)
    return a.astype(a.dtype.newbyteorder("<")) if a.dtype.byteorder == ">" else a


def _split(a: np.ndarray, word: type) -> tuple[np.ndarray, np.ndarray]:
    """A contiguous array's bytes as whole little-endian words of type `word`, and the rest."""
    size = np.dtype(word).itemsize
    if a.nbytes % size == 0 and size % a.dtype.itemsize == 0:  # the usual: whole words
        return a.reshape(-1).view(word), _NO_TAIL
    raw = a.reshape(-1).view(np.uint8)
    n = raw.size // size
    return raw[: size * n].view(word), raw[size * n:]


def step_hash(arr: np.ndarray, floats: bool = False, version: int = 2) -> tuple[int, int]:
    """The checksum of `arr`'s bytes (C order, little-endian) and, when `floats` (a float64
    array), the flat index of its first non-finite value (-1 when all are finite).
    `version` 1 is the checksum of files written before gemlab-h64-2."""
    a = _little(arr)
    floats = bool(floats) and a.dtype == np.float64
    if version == 2:
        words, tail = _split(a, np.uint32)
        h, nonfinite = _hash_lanes(words, tail, a.nbytes, floats)
    else:
        words, tail = _split(a, np.uint64)
        h, nonfinite = _hash_words(words, tail, a.nbytes, _SEEDS, _P, floats, _EXP)
    bad = int(np.flatnonzero(~np.isfinite(a.reshape(-1)))[0]) if nonfinite else -1
    return int(h), bad


@njit(cache=True)
def _hash_rows(words, n_bytes, floats, version, out, nonfinite):
    """The checksum of each row of words (m, w) into out (m,); nonfinite (m,) flags."""
    for r in range(words.shape[0]):
        if version == 2:
            h, bad = _hash_lanes(words[r].view(np.uint32), _NO_TAIL, n_bytes, floats)
        else:
            h, bad = _hash_words(words[r], _NO_TAIL, n_bytes, _SEEDS, _P, floats, _EXP)
        out[r] = h
        nonfinite[r] = bad


def row_hashes(arr: np.ndarray, floats: bool = False,
               version: int = 2) -> tuple[np.ndarray, np.ndarray]:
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
        _hash_rows(words, row, floats, version, out, flags)
    else:
        for r in range(m):
            h, bad = step_hash(a[r], floats, version)
            out[r], flags[r] = h, bad >= 0
    return out, flags
