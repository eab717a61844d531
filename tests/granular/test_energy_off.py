"""A scene without the energy ([output] energy = false): the solvers leave the bookkeeping
out of their loops, the record has no energy column, and the mechanics are those of the
same scene with it, to the bit."""
from pathlib import Path

import numpy as np
import pytest

from gemlab.api import run
from granular import record
from granular.runfile import open_run
from granular.scene import load_scene, parse_scene

from conftest import shipped

ROOT = Path(__file__).resolve().parents[2]
ENERGY_COLUMNS = {*record.ENERGY_SCALARS, *record.ENERGY_WATER_SCALARS, "e_damping"}


def isotropic(tmp_path, name, energy: bool, n=30) -> Path:
    text = shipped("isotropic_paper", {"specimen.n_discs": n})
    assert "[output]" not in text
    f = tmp_path / f"{name}.toml"
    f.write_text(text + f"\n[output]\nenergy = {'true' if energy else 'false'}\n")
    return f


@pytest.mark.parametrize("solver", ["gem", "dem"])
def test_energy_off_leaves_the_mechanics_unchanged_and_records_no_energy(tmp_path, solver):
    on, off = tmp_path / "on.h5", tmp_path / "off.h5"
    run(load_scene(isotropic(tmp_path, "on", True)), on, progress=False, solver=solver)
    run(load_scene(isotropic(tmp_path, "off", False)), off, progress=False, solver=solver)
    with open_run(on) as a, open_run(off) as b:
        assert a.n_steps == b.n_steps == 5 and b.status == "complete"
        cols_a, cols_b = set(a.steps.columns), set(b.steps.columns)
        # the energy columns are those the energy-on run has and the other has not
        assert cols_a - cols_b == ENERGY_COLUMNS & cols_a
        assert {"dD", "dW", "e_contacts"} <= cols_a - cols_b
        assert not cols_b & ENERGY_COLUMNS
        for k in range(a.n_steps):
            sa, sb = a.step(k), b.step(k)
            assert np.array_equal(sa["grains"]["x"], sb["grains"]["x"])
            assert set(sb["contacts"]) == {"i", "j", "fn", "ft"}
            # the energy-on list also has the contacts that opened in the step (fn = 0)
            touching = sa["contacts"]["fn"] > 0
            for key in ("i", "j", "fn", "ft"):
                assert np.array_equal(sa["contacts"][key][touching], sb["contacts"][key])
        # the stresses, iterations and everything else the two records share agree
        shared = sorted((cols_a & cols_b) - {"seconds"})
        assert a.steps[shared].equals(b.steps[shared])


def test_energy_is_a_boolean():
    from granular.errors import InputError
    text = (ROOT / "scenes" / "isotropic_paper.toml").read_text()
    with pytest.raises(InputError, match="output.energy"):
        parse_scene(text + '\n[output]\nenergy = "no"\n')
    assert parse_scene(text).output.energy is True


def test_cyclic_report_of_a_run_without_energy_leaves_out_only_the_energy_parts(tmp_path):
    from gemlab.report import cyclic_report
    text = shipped("undrained_cyclic_paper", {"specimen.n_discs": 30,
                                              "stages.-1.cyclic.amplitude": 5e3,
                                              "stages.-1.cyclic.cycles": 1})
    f = tmp_path / "cyc.toml"
    f.write_text(text + "\n[output]\nenergy = false\n")
    rf = tmp_path / "cyc.h5"
    run(load_scene(f), rf, progress=False)
    out = tmp_path / "report"
    numbers = cyclic_report(rf, out)
    made = {p.name for p in out.iterdir()}
    assert {"fig6_stress_path.png", "fig7_stress_strain.png", "pore_pressure_fabric.png",
            "fig5_fig8_force_networks.png", "steps.csv", "summary.md"} <= made
    assert not made & {"fig9_energy.png", "fig10_dissipation_distribution.png", "table2.csv",
                       "table2.md"}
    assert numbers["table2_top3"] is None and numbers["steps"] == 8
    summary = (out / "summary.md").read_text()
    assert "not recorded: the scene leaves the energy out" in summary
    assert "onset of liquefaction" in summary
    # the command, with the seed table that reads every seed's outcome
    from conftest import gemlab
    res = gemlab("report", str(rf), "--out", str(tmp_path / "again"), "--seeds", str(rf))
    assert res.returncode == 0, res.stderr
    assert "no Table 2: the run has no energy" in res.stdout
    assert (tmp_path / "again" / "summary.md").exists()
