"""Scene validation: every bad scene gets one line naming the field and the reason."""
import pytest

from granular.errors import InputError
from granular.protocols import count_steps, programme
from granular.scene import load_scene, parse_scene
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

GOOD = """
[specimen]
generator = "polydisperse"
n_discs = 50
diameters = [0.6, 0.9, 1.2]
solid_fraction = 0.6
seed = 1
[materials]
disc_disc = { kn = 1e8, kt = 7e7, friction_deg = 25.0 }
disc_wall = { kn = 1e8, kt = 7e7, friction_deg = 0.0 }
[[stages]]
kind = "isotropic"
pressures = [1e4, 2e4]
"""


def test_good_scene_and_defaults():
    s = parse_scene(GOOD)
    assert s.body_force is None and s.pore_water is None      # dry, weightless: left out
    assert s.solver.alpha == 0.75 and s.solver.accuracy == 100.0 and s.solver.max_iter == 5_000_000
    assert s.solver.stress_tol == 25.0
    assert count_steps(s) == 2
    steps = list(programme(s))
    assert list(steps[1].target) == [2e4, 2e4] and steps[1].last_of_stage


def test_shipped_scene_is_valid():
    s = load_scene("scenes/isotropic_paper.toml")
    assert s.specimen.n_discs == 400
    assert s.materials.preparation_friction_deg == 17.5
    assert s.materials.disc_disc.friction_deg == 25.0


BAD = [
    (GOOD.replace("seed = 1", "seed = 1\ncolour = 3"), "specimen.colour: unknown key"),
    (GOOD.replace("n_discs = 50\n", ""), "specimen.n_discs: missing required field"),
    (GOOD.replace("n_discs = 50", 'n_discs = "many"'), "specimen.n_discs: expected a whole number"),
    (GOOD.replace("n_discs = 50", "n_discs = 0"), "specimen.n_discs: must be at least 1"),
    (GOOD.replace("n_discs = 50", "n_discs = 100000000"), "specimen.n_discs: at most"),
    (GOOD.replace("kn = 1e8, kt = 7e7, friction_deg = 25.0", "kn = -1e8, kt = 7e7, friction_deg = 25.0"),
     "materials.disc_disc.kn: must be positive"),
    (GOOD.replace("friction_deg = 25.0", "friction_deg = 95.0"), "materials.disc_disc.friction_deg: must be in [0, 90)"),
    (GOOD.replace("friction_deg = 25.0", "friction_deg = nan"), "materials.disc_disc.friction_deg: must be finite"),
    (GOOD.replace("[1e4, 2e4]", "[1e4, -2e4]"), "stages[0].pressures: every pressure must be positive"),
    (GOOD.replace('kind = "isotropic"', 'kind = "sideways"'), "stages[0].kind: unknown stage kind"),
    (GOOD.replace("[[stages]]", "[[stages]]\nfriction = \"preparation\""), "materials.preparation_friction_deg: required"),
    (GOOD + "[solver]\nalpha = 3.0\n", "solver.alpha: must be at most 1.5"),
    (GOOD + "[solver]\nmethod = \"magic\"\n", "solver.method: unknown method"),
    (GOOD.replace("solid_fraction = 0.6", "solid_fraction = 0.95"), "specimen.solid_fraction: must be in (0, 0.7]"),
    (GOOD + "[boundary]\nkind = \"discs\"\n", "specimen.boundary_disc_diameter: required"),
    ("[specimen\n", "not valid TOML"),
    (GOOD.replace("[[stages]]\nkind = \"isotropic\"\npressures = [1e4, 2e4]\n", ""), "stages: missing required field"),
]


@pytest.mark.parametrize("text,msg", BAD)
def test_bad_scene_names_field_and_reason(text, msg):
    with pytest.raises(InputError) as e:
        parse_scene(text, src="bad.toml")
    line = str(e.value)
    assert "\n" not in line
    assert line.startswith("bad.toml: ")
    assert msg in line


def test_scene_file_errors(tmp_path):
    with pytest.raises(InputError, match="scene file not found"):
        load_scene(tmp_path / "nope.toml")
    p = tmp_path / "bin.toml"
    p.write_bytes(b"\xff\xfe[specimen]")
    with pytest.raises(InputError, match="not UTF-8"):
        load_scene(p)


def test_walls_that_overlap_are_rejected(tmp_path):
    from granular.packing import Packing
    from granular.start import initial_state
    import numpy as np
    s = parse_scene(GOOD)
    pk = Packing(np.array([[0.5, 0.5]]), np.array([0.3]), np.zeros(1, bool), (1.0, 1.0, 0.0, 2.0))
    with pytest.raises(InputError, match="walls overlap"):
        initial_state(s, pk)


def _bad(text, tmp_path, raw=None):
    f = tmp_path / "s.toml"
    if raw is not None:
        f.write_bytes(raw)
    else:
        f.write_text(text)
    with pytest.raises(InputError) as e:
        load_scene(f)
    return str(e.value)


def test_messages_name_the_mistake_as_made(tmp_path):
    """Issue 24, part 7: a misspelt key is named with the key meant (a required one too,
    not reported as missing); a packing beside the generator's keys says which is which; a
    byte-order mark is read past; arrays nested without end are refused in one line."""
    base = (ROOT / "scenes" / "isotropic_paper.toml").read_text()
    msg = _bad(base.replace("n_discs =", "n_disc =", 1), tmp_path)
    assert "specimen.n_disc: unknown key (did you mean \"n_discs\"?)" in msg
    msg = _bad(base.replace("[output]", "[output]\neveryy = 2", 1) if "[output]" in base
               else base + "\n[output]\neveryy = 2\n", tmp_path)
    assert "output.everyy: unknown key (did you mean \"every\"?)" in msg
    msg = _bad(base.replace("[specimen]", "[specimen]\npacking = \"p.csv\"", 1), tmp_path)
    assert "is given by packing" in msg and "generator's" in msg and "unknown key" not in msg
    f = tmp_path / "bom.toml"
    f.write_bytes(b"\xef\xbb\xbf" + base.encode())
    assert load_scene(f).name == "isotropic_paper"
    msg = _bad(None, tmp_path, raw=("x = " + "[" * 2000 + "]" * 2000 + "\n" + base).encode())
    assert "nested too deep" in msg
