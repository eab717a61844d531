"""The solvers declare themselves (granular.solvers): every registered solver resolves to a
class with the Solver protocol's call and a StepStats type whose columns are its own, the
shared code loads no solver package until one is built, and a third solver is its own
module plus one registry line (here a toy one defined in this file)."""
import subprocess
import sys
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from conftest import shipped
from granular import record, solvers
from granular.record import ENERGY_SCALARS, SCALARS, WATER_SCALARS
from granular.scene import parse_scene
from granular.solvers import SOLVERS, SolverKind, load, stats_type


@pytest.mark.parametrize("name", list(SOLVERS))
def test_every_registered_solver_resolves_to_what_it_declares(name):
    k = SOLVERS[name]
    cls = load(k.solver)
    assert callable(getattr(cls, "solve_step_inplace", None))
    st = stats_type(k)
    assert issubclass(st, record.StepStats) and st.COLUMNS
    for col, (unit, meaning, dtype) in st.COLUMNS.items():
        assert unit and meaning and np.dtype(dtype).kind in "if", col
    # a solver's own column never shadows a shared one
    assert not set(st.COLUMNS) & (set(SCALARS) | set(ENERGY_SCALARS) | set(WATER_SCALARS))
    if k.table is not None:  # its defaults are its parser's answer to no table
        assert solvers.parse_settings(k, None) == load(k.settings)(None)


def test_a_scenes_columns_follow_its_options():
    """GEM records FIRE's columns only under method "fire", the landing's only with
    landing; the DEM's damping energy only with [output] energy."""
    base = {"specimen.n_discs": 20}
    cols = lambda ch: set(solvers.columns(parse_scene(shipped("isotropic_paper", {**base, **ch}))))
    jac, fire = cols({}), cols({"solver.method": "fire", "solver.landing": True})
    assert fire - jac == {"fire_restarts", "fire_dt", "fire_capped", "landed"}
    dem = cols({"solver.name": "dem"})
    assert "e_damping" in dem and "e_damping" not in cols({"solver.name": "dem",
                                                           "output.energy": False})


def test_an_unknown_solver_is_named_with_the_known_ones():
    from granular.errors import InputError
    with pytest.raises(InputError, match=r'unknown solver "lammps" \(known: gem, dem, pymunk\)'):
        parse_scene(shipped("isotropic_paper", {"solver.name": "lammps"}))
    with pytest.raises(InputError, match="--solver: unknown solver"):
        parse_scene(shipped("isotropic_paper", {})).with_solver("lammps")


def test_the_shared_code_loads_no_solver_until_one_is_built():
    code = ("import sys, granular.scene, granular.record, granular.solvers, granular.runfile\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'gem', 'dem_reference', "
            "'pymunk'}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


# --- a third solver: this module's toy, registered by one line in the test below ---------

@dataclass(frozen=True)
class ToyStats(record.StepStats):
    COLUMNS: ClassVar[dict] = {
        "toy_steps": ("-", "loading steps the toy solver has run so far", np.int64)}
    toy_steps: int = 0


class ToySolver:
    """GEM's release under another name, counting its steps: a solver from outside the
    registered packages."""
    name = "toy"

    def __init__(self, scene, state):
        from gem.solver import GEMSolver
        self.inner, self.steps = GEMSolver(scene), 0

    def solve_step_inplace(self, state, step, progress=None):
        s = self.inner.solve_step_inplace(state, step, progress=progress)
        self.steps += 1
        return ToyStats(s.iterations, s.residual, s.worst_grain, s.stress_error, s.rebuilds,
                        s.seconds, toy_steps=self.steps)


def test_a_third_solver_is_its_module_plus_one_registry_line(monkeypatch, tmp_path):
    from gemlab import api
    from granular.runfile import open_run
    monkeypatch.setitem(SOLVERS, "toy", SolverKind("toy", f"{__name__}:ToySolver",
                                                   f"{__name__}:ToyStats", "a test's toy"))
    ch = {"specimen.n_discs": 20, "stages.0.pressures": [1.875e4, 3.75e4]}
    toy = parse_scene(shipped("isotropic_paper", {**ch, "solver.name": "toy"}))
    gem = parse_scene(shipped("isotropic_paper", ch))
    api.run(toy, tmp_path / "toy.h5", progress=False)
    api.run(gem, tmp_path / "gem.h5", progress=False)
    with open_run(tmp_path / "toy.h5") as t, open_run(tmp_path / "gem.h5") as g:
        assert t.attrs["solver"] == "toy" and t.attrs["solver_kind"] == "toy"
        assert list(t.steps["toy_steps"]) == [1, 2]
        assert "case_a" not in t.steps.columns      # GEM's own columns are GEM's
        np.testing.assert_array_equal(t.step(-1)["grains"]["x"], g.step(-1)["grains"]["x"])
