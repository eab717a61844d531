"""`gemlab paper` end to end on a small, short cyclic run: every figure, table and summary."""
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import gemlab, gemlab_here, shipped

ROOT = Path(__file__).resolve().parents[2]


def small_cyclic(path, discs, cycles):
    """The paper's cyclic scene at `discs` discs and `cycles` cycles of amplitude 1e4
    dyn/cm, written to `path`; returns the path."""
    path.write_text(shipped("undrained_cyclic_paper", {"specimen.n_discs": discs,
                                                       "stages.-1.cyclic.amplitude": 1e4,
                                                       "stages.-1.cyclic.cycles": cycles}))
    return path


def test_paper_command_on_one_small_seed_writes_its_figures(tmp_path):
    """The small twin of the test below: one seed of 30 discs, one cycle."""
    scene = small_cyclic(tmp_path / "tiny.toml", 30, 1)
    out = tmp_path / "paper"
    res = gemlab("paper", "--scene", str(scene), "--out", str(out), "--quiet", "--seeds", "1")
    assert res.returncode == 0, res.stderr
    seeds = pd.read_csv(out / "seeds.csv")
    assert list(seeds["seed"]) == [1] and (seeds["status"] == "complete").all()
    steps = pd.read_csv(out / "steps.csv")
    assert len(steps) == 16 and (abs(steps["p_total"] - 1.5e5) <= 25.0).all()
    for f in ("fig6_stress_path.png", "fig7_stress_strain.png", "fig9_energy.png"):
        assert (out / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f
    assert "the paper says" in (out / "summary.md").read_text()


@pytest.mark.slow
def test_paper_command_writes_every_part(tmp_path):
    scene = small_cyclic(tmp_path / "small_cyclic.toml", 60, 2)
    out = tmp_path / "paper"
    res = gemlab("paper", "--scene", str(scene), "--out", str(out), "--quiet", "--seeds", "1,4",
                 "--jobs", "2", "--preparation-friction", "17.5,20")
    assert res.returncode == 0, res.stderr
    seeds = pd.read_csv(out / "seeds.csv")
    assert list(seeds["seed"]) == [1, 4, 1, 4] and (seeds["status"] == "complete").all()
    assert list(seeds["preparation_friction_deg"]) == [17.5, 17.5, 20.0, 20.0]
    assert (out / "seeds" / "seed_4.h5").exists() and (out / "seeds" / "prep_20_seed_1.h5").exists()
    first = pd.read_csv(out / "steps.csv")   # the figures come from the first seed
    assert seeds["cyclic_steps"].iloc[0] == len(first)
    # two seeds, or two frictions, give different specimens
    assert seeds["void_ratio"].nunique() == 4
    for f in ("fig5_fig8_force_networks.png", "fig6_stress_path.png", "fig7_stress_strain.png",
              "fig9_energy.png", "fig10_dissipation_distribution.png",
              "pore_pressure_fabric.png"):
        data = (out / f).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, f
    t2 = pd.read_csv(out / "table2.csv")
    assert len(t2) == 20 and list(t2["ranking"]) == list(range(1, 21))
    assert (t2["dD/sigma0"].diff().dropna() <= 0).all()          # ranked by dD
    assert ((t2["P_max %"] > 0) & (t2["P_max %"] <= 100)).all()
    steps = pd.read_csv(out / "steps.csv")
    assert len(steps) == 32 and steps["k"].iloc[0] == 1
    assert (abs(steps["p_total"] - 1.5e5) <= 25.0).all()       # total mean stress held
    summary = (out / "summary.md").read_text()
    assert "the paper says" in summary and "third cycle" in summary
    assert "Every seed of this preparation" in summary and "| 4 |" in summary
    assert "friction 17.5 deg" in summary and "friction 20 deg" in summary
    assert "by preparation: 17.5 deg:" in summary and "20 deg:" in summary
    # the report alone, from the run files
    res = gemlab("report", str(out / "small_cyclic.h5"), "--out", str(tmp_path / "again"),
                 "--seeds", str(out / "seeds" / "seed_4.h5"),
                 str(out / "seeds" / "prep_20_seed_1.h5"),
                 str(out / "seeds" / "prep_20_seed_4.h5"))
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "again" / "table2.md").read_text() == (out / "table2.md").read_text()
    again = (tmp_path / "again" / "summary.md").read_text()
    assert again.split("## Every seed")[1] == summary.split("## Every seed")[1]


def test_report_writes_every_steps_dissipation_and_the_animation(tmp_path):
    """gemlab report: every step's dD / sigma_0 and P_max (the largest contact's share of
    the step's positive dissipation, recomputed here from the record's per-contact dd),
    the figure beside the paper's Table 2, and animation.gif with a frame a step;
    --no-animation leaves the GIF out."""
    import numpy as np
    from PIL import Image

    from gemlab.api import run
    from gemlab.report import PAPER_TABLE2
    from granular.runfile import open_run
    scene = small_cyclic(tmp_path / "tiny.toml", 30, 1)
    h5 = run(scene, tmp_path / "tiny.h5", progress=False)
    out = tmp_path / "rep"
    r = gemlab_here("report", h5, "--out", out)
    assert r.returncode == 0, r.stderr
    per = pd.read_csv(out / "dissipation_per_step.csv")
    with open_run(h5) as rf:
        st = rf.steps
        cyc = st.index[st["stage"] == 1]
        sigma0 = float(st.loc[cyc[0], "p_total"])
        want = []
        for k in cyc:
            dd = np.asarray(rf.step(int(k))["contacts"]["dd"])
            pos = dd[dd > 0]
            want.append(100 * pos.max() / pos.sum() if pos.size else 0.0)
        dD = st.loc[cyc, "dD"].to_numpy() / sigma0
    assert list(per["step"]) == list(range(1, 17))
    assert np.allclose(per["P_max %"], want, rtol=1e-12)
    assert np.allclose(per["dD/sigma0"], dD, rtol=1e-12)
    assert (out / "fig_dissipation_per_step.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(out / "animation.gif") as gif:
        assert gif.n_frames == 16 and gif.size[0] > 300
    assert not list(out.glob(".*part*"))
    r = gemlab_here("report", h5, "--out", tmp_path / "rep2", "--no-animation")
    assert r.returncode == 0 and not (tmp_path / "rep2" / "animation.gif").exists()
    # the paper's Table 2 as transcribed: ranked by dD, twenty steps, P_max in (0, 100)
    dd = [row[3] for row in PAPER_TABLE2]
    assert len(PAPER_TABLE2) == 20 and dd == sorted(dd, reverse=True)
    assert (dd[0], dd[-1]) == (2.739e-3, 0.113e-3)


def test_the_spread_over_seeds_places_the_papers_figures():
    """Median and range over seeds, a seed without an onset counted as later than the
    programme, and the paper's value inside, below or above our range."""
    from gemlab.report import spread_section
    rows = [{"ru_0.9_cycle": 2, "top_dD": 1e-3, "programme_cycles": 4,
             "top_dD_at_large_strain": True},
            {"ru_0.9_cycle": None, "top_dD": 2e-3, "programme_cycles": 4,
             "top_dD_at_large_strain": False},
            {"ru_0.9_cycle": None, "top_dD": 4e-3, "programme_cycles": 4}]
    text = spread_section(rows)
    onset = next(line for line in text.splitlines() if line.startswith("| onset cycle"))
    assert "| 3 | > 4 | 2 to > 4 | yes |" in onset          # median of 2, 5, 5
    top = next(line for line in text.splitlines() if line.startswith("| largest step"))
    assert "| 2.739e-03 | 2.000e-03 | 1.000e-03 to 4.000e-03 | yes |" in top
    assert "in 1 of 2 seeds" in text
    assert spread_section(rows[:1]) == ""                      # one seed has no spread
    low = spread_section([{"top_dD": 5e-3}, {"top_dD": 6e-3}])
    assert "below ours" in low and "| onset cycle" not in low


def test_animation_frames_spread_over_the_steps():
    from gemlab.animation import frames
    assert list(frames(5, 160)) == [0, 1, 2, 3, 4]
    f = frames(640, 160)
    assert len(f) == 160 and f[0] == 0 and f[-1] == 639 and np.all(np.diff(f) > 0)


def test_report_refuses_a_run_without_a_cyclic_stage(tmp_path):
    text = (ROOT / "scenes" / "isotropic_paper.toml").read_text().replace(
        "n_discs = 400 ", "n_discs = 30 ")
    scene = tmp_path / "iso.toml"
    scene.write_text(text)
    h5 = tmp_path / "iso.h5"
    assert gemlab("run", str(scene), "--out", str(h5), "--quiet").returncode == 0
    res = gemlab("report", str(h5))
    assert res.returncode == 2 and "cyclic report needs" in res.stderr


def test_scene_variants_hold_exactly_the_values_asked_for():
    from gemlab.paper import parse_seeds, variant_text
    from granular.scene import load_scene, parse_scene
    sc = load_scene(ROOT / "scenes" / "undrained_cyclic_paper.toml")
    v = parse_scene(variant_text(sc, seed=7, preparation_friction=15.0))
    assert v.specimen.seed == 7 and v.materials.preparation_friction_deg == 15.0
    assert v.stages == sc.stages and v.materials.disc_disc == sc.materials.disc_disc
    assert parse_seeds("1-3,7") == [1, 2, 3, 7]


def test_paper_refuses_bad_seeds_and_friction(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    for args, word in ((["--seeds", "3-1"], "--seeds"), (["--seeds", "1,1"], "twice"),
                       (["--seeds", "x"], "--seeds"),
                       (["--preparation-friction", "95"], "--preparation-friction"),
                       (["--preparation-friction", "15,x"], "--preparation-friction"),
                       (["--preparation-friction", "15,15"], "twice"),
                       (["--jobs", "0"], "--jobs")):
        res = gemlab_here("paper", "--out", str(tmp_path / "p"), *args)
        assert res.returncode == 2 and word in res.stderr and "Traceback" not in res.stderr
        assert not (tmp_path / "p").exists()
