"""The record refuses non-finite values; a dry, weightless, kt = 0 scene stores nothing it
does not declare."""
import numpy as np
import pytest

from conftest import make, strain_stage
from granular import record
from granular.errors import SolverError


def test_check_finite_names_field():
    rec = {"scalars": {"p": 1.0}, "grains": {"x": np.array([[0.0, np.nan]])}}
    with pytest.raises(SolverError, match="grains field x is not finite"):
        record.check_finite(rec, 3)
    record.check_finite({"scalars": {"p": 1.0}}, 3)


def test_kt_zero_scene_declares_no_rotations_and_no_body_force():
    scene, st = make(strain_stage(), [[0.5, 0.5]], [0.5], box=(0, 1, 0, 1), kt=0.0, kt_w=0.0,
                     phi=0.0)
    f = record.fields(scene, st)
    assert "w" not in f["grain_fields"]
    assert scene.body_force is None and scene.pore_water is None
    assert not any("pore" in k or k == "u" for k in f["scalar_fields"])
    scene2, st2 = make(strain_stage(), [[0.5, 0.5]], [0.5], box=(0, 1, 0, 1))
    assert "w" in record.fields(scene2, st2)["grain_fields"]
