"""The stage kinds in one table (granular.protocols.STAGE_KINDS): each row's steps do what
its flags say, the scene parser and the steps read the same row, and a scene names only
kinds of the table."""
import numpy as np
import pytest

from granular.protocols import AXES, PQ, STAGE_KINDS, cyclic_targets, stage_steps
from granular.scene import Stage

VALUES = {
    "isotropic": {"pressures": [1e4, 2e4, 4e4]},
    "stress": {"sigma_x": [1e4, 2e4], "sigma_y": [3e4, 5e4]},
    "strain": {"d_eps_x": 1e-3, "d_eps_y": -2e-3, "steps": 4},
    "mixed_shear": {"d_gamma": 1e-3, "p": 1.5e5, "steps": 3},
    "constant_volume_shear": {"cyclic": {"increment": 2.5e3, "amplitude": 5e3, "cycles": 2}},
    "undrained_shear": {"p": 1.5e5, "q": [2.5e3, 5e3, 2.5e3]},
    "biaxial": {"sigma_3": 1.5e5, "d_eps": 1e-3, "eps_end": 3e-3, "steps": 3,
                "undrained": False},
    "simple_shear": {"normal": "constant_stress", "undrained": False, "sigma_n": 1.5e5,
                     "cyclic": {"increment": 1e3, "amplitude": 2e3, "cycles": 1}},
    "motion": {"duration": 0.03, "steps": 3},
}


def test_every_kind_has_values_here():
    assert set(VALUES) == set(STAGE_KINDS)


@pytest.mark.parametrize("name", list(STAGE_KINDS))
def test_a_kinds_steps_do_what_its_flags_say(name):
    kind = STAGE_KINDS[name]
    steps = list(stage_steps(Stage(name, VALUES[name], "test"), 2))
    assert steps and all(s.stage == 2 and s.kind == name for s in steps)
    assert [s.index for s in steps] == list(range(len(steps)))
    assert [s.last_of_stage for s in steps] == [False] * (len(steps) - 1) + [True]
    for s in steps:
        # strain: both axes strain-controlled, the increment on the axes
        assert (not s.stress_mode.any()) == kind.strain
        if kind.strain:
            assert np.array_equal(s.M, AXES)
            assert np.array_equal(s.d_eps, [VALUES[name].get("d_eps_x", 0.0),
                                            VALUES[name].get("d_eps_y", 0.0)])
        # dynamic: equal steps of free motion that last the stage's duration
        assert (s.duration > 0.0) == kind.dynamic
        # shear: the q mode (second of p, q) stress-controlled at the programme's target
        if kind.shear:
            assert np.array_equal(s.M, PQ) and s.stress_mode[1]
        assert s.undrained == kind.undrained
    if kind.shear:
        v = VALUES[name]
        q = v["q"] if "q" in v else cyclic_targets(**v["cyclic"])
        assert [s.target[1] for s in steps] == q
    if name == "isotropic":
        assert [tuple(s.target) for s in steps] == [(p, p) for p in VALUES[name]["pressures"]]
    if name == "stress":
        assert [tuple(s.target) for s in steps] == list(zip(VALUES[name]["sigma_x"],
                                                           VALUES[name]["sigma_y"]))
    if name == "biaxial":  # sigma_x held at sigma_3, y compressed by d_eps a step
        assert all(tuple(s.stress_mode) == (True, False) and s.target[0] == 1.5e5
                   and np.allclose(s.d_eps, [0.0, 1e-3]) for s in steps) and len(steps) == 3
    if name == "simple_shear":  # tau stress-controlled, sigma_y held, x's strain held
        assert all(s.shear_stress_mode and tuple(s.stress_mode) == (False, True)
                   and s.target[1] == 1.5e5 and not s.d_eps.any() for s in steps)
        assert [s.shear_target for s in steps] == cyclic_targets(1e3, 2e3, 1)
    if name == "motion":
        assert np.allclose([s.duration for s in steps], 0.01, rtol=1e-15)
    if name == "mixed_shear":
        assert all(s.target[0] == 1.5e5 and s.stress_mode[0] and not s.stress_mode[1]
                   and np.isclose(s.dz[1], 1e-3) for s in steps)


def test_the_scene_parser_reads_the_same_table(tmp_path):
    """An unknown kind is refused naming the table's kinds, in its order."""
    from conftest import shipped
    from granular.errors import InputError
    from granular.scene import parse_scene
    text = shipped("isotropic_paper").replace('kind = "isotropic"', 'kind = "isotropik"', 1)
    with pytest.raises(InputError, match="known: " + ", ".join(STAGE_KINDS)):
        parse_scene(text)
