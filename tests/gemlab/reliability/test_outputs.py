"""Outputs that never destroy inputs, and --resume's identity checks on a complete file.

Every command refuses, with exit status 2 and one line, an output path that is one of its
inputs (by inode: a hard or symbolic link too), that is not a regular file (a folder, a
pipe) or that is empty; --overwrite replaces only a gemlab run file. The inputs are
checked to be byte for byte as they were.
"""
import os
from pathlib import Path

import pytest

from gemlab.cli import main
from granular.runfile import open_run
from granular.variant import scene_variant

from conftest import shipped

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    d = tmp_path_factory.mktemp("outputs")
    scene = d / "s.toml"
    scene.write_text(shipped("isotropic_paper", {"specimen.n_discs": 30}))
    run = d / "s.h5"
    assert main(["run", str(scene), "--out", str(run), "--quiet"]) == 0
    packing = d / "p.csv"
    assert main(["pack", str(scene), "--out", str(packing)]) == 0
    from_csv = d / "from_csv.toml"
    text = scene.read_text()
    start, end = text.index("[specimen]"), text.index("[materials]")
    from_csv.write_text(text[:start] + '[specimen]\npacking = "p.csv"\n\n' + text[end:])
    return d, scene, run, packing, from_csv


def refused(capsys, argv, *keep):
    """The command exits 2 with one line on stderr, and every file of `keep` is as it was."""
    before = {p: p.read_bytes() for p in keep}
    capsys.readouterr()
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gemlab: "), err
    for p, data in before.items():
        assert p.read_bytes() == data, p
    return err[0]


def test_an_output_that_is_an_input_is_refused(made, capsys):
    d, scene, run, packing, from_csv = made
    assert "is the scene file" in refused(capsys, ["pack", scene, "--out", scene], scene)
    assert "is the scene's packing" in refused(capsys, ["pack", from_csv, "--out", packing],
                                               packing)
    for extra in ([], ["--overwrite"], ["--resume"]):
        assert "is the scene file" in refused(capsys, ["run", scene, "--out", scene, *extra],
                                              scene)
        assert "packing" in refused(capsys, ["run", from_csv, "--out", packing, *extra],
                                    packing)
        line = refused(capsys, ["run", scene, "--from", run, "--out", run, *extra], run)
        assert "starts from" in line
    link = d / "link.toml"
    link.symlink_to(scene)
    hard = d / "hard.toml"
    os.link(scene, hard)
    for alias in (link, hard):
        assert "is the scene file" in refused(capsys, ["run", scene, "--out", alias,
                                                       "--overwrite"], scene)
        assert "is the scene file" in refused(capsys, ["pack", scene, "--out", alias], scene)


def test_an_output_that_is_not_a_regular_file_or_empty_is_refused(made, capsys, tmp_path):
    d, scene, run, packing, _ = made
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    folder = tmp_path / "folder"
    folder.mkdir()
    for out, kind in ((fifo, "a pipe"), (folder, "a folder")):
        for extra in ([], ["--overwrite"]):
            assert kind in refused(capsys, ["run", scene, "--out", out, *extra])
        assert kind in refused(capsys, ["pack", scene, "--out", out])
    assert fifo.exists() and folder.is_dir()
    for argv in (["run", scene, "--out", "", "--overwrite"], ["run", scene, "--out", ""],
                 ["pack", scene, "--out", ""], ["export", run, "--vtk", ""],
                 ["report", run, "--out", ""]):
        assert "empty path" in refused(capsys, argv)
    for argv in (["export", run, "--vtk", scene], ["report", run, "--out", scene],
                 ["paper", "--out", scene], ["compare", "--out", scene]):
        assert "not a folder" in refused(capsys, argv, scene)


def test_overwrite_replaces_only_a_run_file(made, capsys, tmp_path):
    d, scene, run, packing, _ = made
    other = tmp_path / "notes.h5"
    other.write_text("my notes\n")
    assert "replaces only a gemlab run file" in refused(
        capsys, ["run", scene, "--out", other, "--overwrite"], other)
    assert "replaces only a gemlab run file" in refused(
        capsys, ["run", scene, "--out", packing, "--overwrite"], packing)
    assert "not a gemlab packing file" in refused(capsys, ["pack", scene, "--out", other],
                                                  other)
    copy = tmp_path / "copy.h5"
    copy.write_bytes(run.read_bytes())
    assert main(["run", str(scene), "--out", str(copy), "--overwrite", "--quiet"]) == 0
    copy_csv = tmp_path / "copy.csv"
    copy_csv.write_bytes(packing.read_bytes())
    assert main(["pack", str(scene), "--out", str(copy_csv)]) == 0  # its own kind: replaced
    assert copy_csv.read_bytes() == packing.read_bytes()


def test_resume_of_a_complete_file_checks_what_it_is(made, capsys, tmp_path):
    d, scene, run, _, _ = made
    other = tmp_path / "other.toml"
    other.write_text(scene_variant(scene.read_text(), {"specimen.seed": 2}))
    line = refused(capsys, ["run", other, "--out", run, "--resume"], run)
    assert "another scene" in line
    line = refused(capsys, ["run", scene, "--out", run, "--resume", "--solver", "dem"], run)
    assert "--resume" in line
    before = run.read_bytes()
    assert main(["run", str(scene), "--out", str(run), "--resume", "--quiet"]) == 0
    assert "nothing to resume" in capsys.readouterr().err
    assert run.read_bytes() == before
    with open_run(run) as rf:
        assert rf.status == "complete"
