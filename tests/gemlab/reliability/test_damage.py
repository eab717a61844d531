"""Run files changed after they were written are refused, naming the dataset and the step:
a flipped bit in the data or the index, a NaN or an out-of-range index written with h5py,
attributes that contradict the arrays, a missing static array (issue 24, part 4). Every
reader refuses with exit 2 and one line, and leaves nothing behind: `info --verify`,
`export`, `report`, `run --from`.

The damage is made with h5py or by flipping a byte of a dataset's stored chunk, whose
place in the file h5py gives; the good file passes every reader.
"""
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import gemlab_here
from granular.kernels import row_hashes, step_hash
from granular.runfile import RunDamageError, open_run

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def made(shared_cyclic_run):
    return shared_cyclic_run  # read only: the damage is done to copies


def flip_byte(path: Path, dataset: str, byte: int) -> None:
    """Flip one bit of the byte at `byte` of the dataset's first stored chunk."""
    with h5py.File(path, "r") as f:
        info = f[dataset].id.get_chunk_info(0)
    assert byte < info.size
    with open(path, "r+b") as fh:
        fh.seek(info.byte_offset + byte)
        b = fh.read(1)
        fh.seek(info.byte_offset + byte)
        fh.write(bytes([b[0] ^ 0x10]))


def with_h5py(change):
    def damage(path: Path, n: int):
        with h5py.File(path, "r+") as f:
            change(f, n)
    return damage


def row_of(f, step: int) -> int:
    return int(f["index/contact_offsets"][step]) + 2


def forged(change, name: str, step: int):
    """`change`, then the step's checksum of dataset `name` written to match it: damage only
    the value checks see."""
    def damage(f, n):
        change(f, n)
        sums = f["index/checksums"]
        fields = sums.attrs["fields"]
        col = (fields.decode() if isinstance(fields, bytes) else fields).split().index(name)
        off = f["index/contact_offsets"]
        rows = f[name][off[step]:off[step + 1]] if name.startswith("contacts/") \
            else f[name][step]
        sums[step, col] = np.uint64(step_hash(rows)[0])
    return with_h5py(damage)


DAMAGE = {
    # name: (how, the words the message must hold)
    "bit in grains/x": (lambda p, n: flip_byte(p, "grains/x", 3 * 16 * n + 8 * 5 + 3),
                        ["grains/x", "step 3", "checksum"]),
    "bit in contacts/fn": (lambda p, n: flip_byte(p, "contacts/fn", 8 * 17 + 6),
                           ["contacts/fn", "step 0", "checksum"]),
    "bit in scalars/p": (lambda p, n: flip_byte(p, "scalars/p", 8 * 9 + 1),
                         ["scalars/p", "step 9", "checksum"]),
    "bit in index/checksums": (lambda p, n: flip_byte(p, "index/checksums", 8 * 3 + 2),
                               ["step 0", "checksum"]),
    "bit in index/contact_offsets": (lambda p, n: flip_byte(p, "index/contact_offsets", 8 * 6 + 1),
                                     ["index/contact_offsets"]),
    "NaN written in grains/x": (with_h5py(lambda f, n: f["grains/x"].__setitem__((7, 3, 0), np.nan)),
                                ["grains/x", "step 7"]),
    "contact index past the grains": (with_h5py(lambda f, n: f["contacts/j"].__setitem__(row_of(f, 2), 10 ** 6)),
                                      ["contacts/j", "step 2"]),
    "n_grains contradicts the arrays": (with_h5py(lambda f, n: f.attrs.__setitem__("n_grains", np.int64(n - 1))),
                                        ["grains/", "n_grains"]),
    "radius changed": (with_h5py(lambda f, n: f["static/r"].__setitem__(3, f["static/r"][3] * 1.0000001)),
                       ["static/r", "SHA-256"]),
    "radii removed": (with_h5py(lambda f, n: f["static"].__delitem__("r")), ["static/r", "missing"]),
    "counter beyond the data": (with_h5py(lambda f, n: f["index/n_complete"].__setitem__(0, 10 ** 3)),
                                ["the index counts 1000"]),
    "index past the grains, checksum forged": (
        forged(lambda f, n: f["contacts/j"].__setitem__(row_of(f, 2), 10 ** 6), "contacts/j", 2),
        ["contacts/j", "step 2", "1000000 is outside"]),
    "NaN, checksum forged": (
        forged(lambda f, n: f["grains/x"].__setitem__((7, 3, 0), np.nan), "grains/x", 7),
        ["grains/x", "step 7", "nan is not finite"]),
    "declarations garbled": (with_h5py(lambda f, n: f["index/checksums"].attrs.__setitem__("checks", '{"finite": ["grains/q"], "ranges": {}}')),
                             ["index/checksums", "'checks'", "grains/q"]),
    "offset entry changed": (with_h5py(lambda f, n: f["index/contact_offsets"].__setitem__(4, 10 ** 7)),
                             ["index/contact_offsets", "entry 4"]),
}


gemlab = gemlab_here


def test_the_good_file_passes_every_reader(made, tmp_path):
    scene, good = made
    res = gemlab("info", good, "--verify", "--quiet")
    assert res.returncode == 0 and "verified, complete" in res.stdout, res.stderr
    with open_run(good) as rf:
        n = rf.verify()
        assert n["checksums"] and n["steps"] == rf.n_steps == 45
    assert gemlab("export", good, "--vtk", tmp_path / "vtk").returncode == 0
    assert gemlab("report", good, "--out", tmp_path / "rep").returncode == 0
    res = gemlab("run", scene, "--from", good, "--out", tmp_path / "from.h5", "--quiet")
    assert res.returncode == 0, res.stderr


#: the kinds every reader is given in the default run (one of each family: a flipped bit,
#: a value behind a forged checksum, a part removed, a contradicting index); the others
#: go to `info --verify` there and to every reader in the slow run
EVERY_READER = ("bit in grains/x", "NaN, checksum forged", "radii removed",
                "counter beyond the data")


@pytest.mark.parametrize("kind,every", [
    *[(k, True) for k in EVERY_READER],
    *[(k, False) for k in DAMAGE if k not in EVERY_READER],
    *[pytest.param(k, True, marks=pytest.mark.slow) for k in DAMAGE if k not in EVERY_READER]])
def test_damage_is_refused_by_every_reader_naming_it(made, tmp_path, kind, every):
    scene, good = made
    bad = tmp_path / "bad.h5"
    shutil.copy(good, bad)
    with open_run(good) as rf:
        n = rf.n_grains
    how, words = DAMAGE[kind]
    how(bad, n)
    readers = {"info --verify": ["info", bad, "--verify", "--quiet"],
               "export": ["export", bad, "--vtk", tmp_path / "vtk"],
               "report": ["report", bad, "--out", tmp_path / "rep"],
               # --from reads its last step: damage there or in what every step shares
               "run --from": ["run", scene, "--from", bad, "--out", tmp_path / "from.h5"]}
    if not every:
        readers = {"info --verify": readers["info --verify"]}
    for name, argv in readers.items():
        res = gemlab(*argv)
        if name == "run --from" and res.returncode == 0:
            # the damage is in a step --from does not read: refused by the others
            assert kind in ("bit in grains/x", "bit in contacts/fn", "bit in scalars/p",
                            "NaN written in grains/x", "contact index past the grains",
                            "bit in index/checksums", "index past the grains, checksum forged",
                            "NaN, checksum forged"), kind
            (tmp_path / "from.h5").unlink()
            continue
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 2 and len(lines) == 1, (name, res.stderr)
        assert "damaged run file" in lines[0], (name, lines[0])
        for w in words:
            assert w in lines[0], (name, w, lines[0])
    assert not (tmp_path / "vtk").exists() and not (tmp_path / "rep").exists()
    assert not (tmp_path / "from.h5").exists()


@pytest.mark.parametrize("version", [2, 1])
def test_checksums_see_every_single_bit(made, version):
    """The checksum of a step changes for every single flipped bit of its data (each lane
    of the hash is a chain of bijections), here every bit of 64 random words, and for a
    change of a whole 64-bit word; both checksums a reader knows."""
    with open_run(made[1]) as rf:
        x = np.ascontiguousarray(rf.step(5)["grains"]["x"])
    h0 = step_hash(x, version=version)[0]
    words = x.reshape(-1).view(np.uint64)
    rng = np.random.default_rng(7)
    for w in rng.choice(words.size, 64, replace=False):
        for bit in range(64):
            y = words.copy()
            y[w] ^= np.uint64(1) << np.uint64(bit)
            assert step_hash(y.view(np.float64).reshape(x.shape), version=version)[0] != h0
        y = words.copy()
        y[w] = ~y[w]
        assert step_hash(y.view(np.float64).reshape(x.shape), version=version)[0] != h0
    rows, _ = row_hashes(np.stack([x, x]), version=version)
    assert int(rows[0]) == int(rows[1]) == h0


def h64_2(data: bytes) -> int:
    """gemlab-h64-2 written from its definition (docs/runfile.md), in Python integers."""
    M32, M64, P32, P64 = 2**32 - 1, 2**64 - 1, 0x01000193, 0x100000001B3
    h = [(0x811C9DC5 ^ (k * 0x9E3779B9)) & M32 for k in range(64)]
    n = len(data) // 4
    for t in range(n):
        w = int.from_bytes(data[4 * t:4 * t + 4], "little")
        h[t % 64] = ((h[t % 64] ^ w) * P32) & M32
    h[0] = ((h[0] ^ int.from_bytes(data[4 * n:], "little")) * P32) & M32
    out = ((len(data) * P64) & M64) ^ (h[0] | h[1] << 32)
    for j in range(1, 32):
        v = h[2 * j] | h[2 * j + 1] << 32
        out ^= ((v << j) | (v >> (64 - j))) & M64
    return out


@pytest.mark.parametrize("arr", [
    np.arange(5.0), np.zeros((3, 2)), np.array([], float), np.arange(7, dtype=np.int8),
    np.arange(6, dtype=np.int32), np.array([True, False, True]), np.arange(3, dtype=">f8"),
    np.random.default_rng(3).normal(size=(70, 2)), np.random.default_rng(4).normal(size=97),
    np.random.default_rng(5).integers(-9, 9, 131).astype(np.int16)],
    ids=lambda a: f"{a.dtype.str}{a.shape}")
def test_the_checksum_is_its_definition(arr):
    """The numba kernel of gemlab-h64-2 (64 lanes, whole 256-byte blocks, a remainder of
    words and of bytes) against the definition written out in Python integers; and the
    finite test it carries finds the first non-finite float64 wherever it is."""
    little = np.ascontiguousarray(arr, dtype=arr.dtype.newbyteorder("<"))
    assert step_hash(arr)[0] == h64_2(little.tobytes())
    if arr.dtype.kind == "f" and arr.size:
        for pos in {0, 1, arr.size // 2, arr.size - 1}:
            for bad in (np.inf, -np.inf, np.nan):
                y = arr.astype(np.float64).reshape(-1)
                y[pos] = bad
                assert step_hash(y.reshape(arr.shape), floats=True)[1] == pos
        assert step_hash(np.full(arr.shape, 1.7e308), floats=True)[1] == -1


def test_files_with_the_first_checksum_are_still_read(made, tmp_path):
    """A run file whose checksums are gemlab-h64-1 (written before gemlab-h64-2) is read
    and checked with that checksum: it verifies whole, and a changed value is refused."""
    old = tmp_path / "h64-1.h5"
    shutil.copy(made[1], old)
    with h5py.File(old, "r+") as f:
        sums = f["index/checksums"]
        names = sums.attrs["fields"]
        names = (names.decode() if isinstance(names, bytes) else names).split()
        offsets = f["index/contact_offsets"][()]
        for c, name in enumerate(names):
            g = name.split("/", 1)[0]
            for k in range(sums.shape[0]):
                rows = f[name][offsets[k]:offsets[k + 1]] if g == "contacts" else f[name][k]
                sums[k, c] = np.uint64(step_hash(rows, version=1)[0])
        sums.attrs["hash"] = "gemlab-h64-1"
    with open_run(old) as rf, open_run(made[1]) as new:
        assert rf.verify()["steps"] == new.n_steps
        assert rf.digest() == new.digest()
    with h5py.File(old, "r+") as f:
        f["grains/x"][2, 0, 0] += 1e-9
    with pytest.raises(RunDamageError, match=r"grains/x: step 2: the data do not match"):
        with open_run(old) as rf:
            rf.step(2)
