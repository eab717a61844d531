"""The biaxial stage with walls, end to end, and its report (gemlab.biaxial_report): the
confining stress held, the axial strain as stated, and the report's numbers those of the
record by their definitions."""
import math

import numpy as np
import pytest

from conftest import gemlab_here

SCENE = """
[scene]
name = "biaxial"
[specimen]
generator = "polydisperse"
n_discs = 60
diameters = [0.6, 0.9, 1.2]
solid_fraction = 0.55
seed = 1
[materials]
disc_disc = {{ kn = 1e8, kt = 7e7, friction_deg = 25.0 }}
disc_wall = {{ kn = 1e8, kt = 7e7, friction_deg = 0.0 }}
{water}
[boundary]
kind = "walls"
[[stages]]
kind = "isotropic"
pressures = [3.75e4, 1.5e5]
[[stages]]
kind = "biaxial"
sigma_3 = 1.5e5
d_eps = 2e-3
eps_end = 0.04
{undrained}
[solver]
method = "fire"
landing = true
accuracy = 10.0
stress_tol = 25.0
"""


@pytest.mark.parametrize("undrained", [False, True])
def test_a_biaxial_test_runs_to_its_strain_and_is_reported(tmp_path, undrained):
    from gemlab import api
    from gemlab.biaxial_report import RESIDUAL_SHARE
    from granular.runfile import open_run
    text = SCENE.format(water="[pore_water]\nbulk_modulus = 2e7" if undrained else "",
                        undrained="undrained = true" if undrained else "")
    path = tmp_path / "b.toml"
    path.write_text(text)
    out = api.run(path, tmp_path / "b.h5", progress=False)
    with open_run(out) as rf:
        st = rf.steps
    d = st[st["stage"] == 1]
    e0 = st[st["stage"] == 0].iloc[-1]
    assert len(d) == 20
    assert float(d["eps_y"].iloc[-1] - e0["eps_y"]) == pytest.approx(0.04, rel=1e-6)
    lateral = d["sigma_xx"] + (d["u"] if undrained else 0.0)   # total when undrained
    np.testing.assert_allclose(lateral, 1.5e5, atol=25.0)
    if undrained:  # the water keeps the volume: eps_v within Kw's compliance
        assert float(np.abs(d["eps_x"] + d["eps_y"] - e0["eps_x"] - e0["eps_y"]).max()) < 0.01
    r = gemlab_here("report", out, "--out", tmp_path / "rep")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "rep" / "biaxial.png").stat().st_size > 10_000
    summary = (tmp_path / "rep" / "summary.md").read_text()
    ratio = ((d["sigma_yy"] - d["sigma_xx"]) / (d["sigma_yy"] + d["sigma_xx"])).to_numpy()
    k = int(np.argmax(ratio))
    assert f"{ratio[k]:.4f} at step {k + 1}" in summary
    n = max(1, math.ceil(RESIDUAL_SHARE * len(d)))
    assert f"{np.mean(ratio[-n:]):.4f}, friction angle" in summary
    ea = np.concatenate([[0.0], (d["eps_y"] - e0["eps_y"]).to_numpy()])
    ev = np.concatenate([[0.0], (d["eps_x"] + d["eps_y"] - e0["eps_x"] - e0["eps_y"]).to_numpy()])
    dil = -np.diff(ev) / np.diff(ea)
    assert f"at the peak | {dil[k]:.4f}" in summary


@pytest.mark.parametrize("change,what", [
    ("eps_end = 0.04", "eps_end = 0.041"),
    ("d_eps = 2e-3", "d_eps = 0.02"),
])
def test_a_bad_biaxial_stage_is_refused_in_one_line(tmp_path, change, what):
    text = SCENE.format(water="", undrained="").replace(change, what)
    path = tmp_path / "b.toml"
    path.write_text(text)
    r = gemlab_here("check", path)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert what.split(" =")[0] in r.stderr
