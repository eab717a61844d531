"""The one scene writer (granular.variant): a variant holds exactly the values asked for and
nothing else changes; bad paths and values are refused in one line."""
import tomllib
from pathlib import Path

import pytest

from granular.errors import InputError
from granular.scene import parse_scene
from granular.variant import scene_variant, write_scene

ROOT = Path(__file__).resolve().parents[2]
SCENES = sorted(p.name for p in (ROOT / "scenes").glob("*.toml"))


@pytest.mark.parametrize("scene", SCENES)
def test_scene_data_written_out_read_back_the_same(scene):
    data = tomllib.loads((ROOT / "scenes" / scene).read_text())
    assert tomllib.loads(write_scene(data, header="a\nb")) == data


@pytest.mark.parametrize("scene", SCENES)
def test_a_variant_changes_what_it_names_and_nothing_else(scene):
    text = (ROOT / "scenes" / scene).read_text()
    v = scene_variant(text, {"specimen.seed": 7, "materials.disc_disc.kt": 3.5e7,
                             "stages.0.friction": "test", "solver.landing": True},
                      header="seven")
    assert v.startswith("# seven\n")
    old, new = tomllib.loads(text), tomllib.loads(v)
    assert new["specimen"]["seed"] == 7 and new["materials"]["disc_disc"]["kt"] == 3.5e7
    assert new["stages"][0]["friction"] == "test" and new["solver"]["landing"] is True
    old["specimen"]["seed"] = 7
    old["materials"]["disc_disc"]["kt"] = 3.5e7
    old["stages"][0]["friction"] = "test"
    old["solver"]["landing"] = True
    assert new == old
    sc = parse_scene(v)
    assert sc.specimen.seed == 7 and sc.materials.disc_disc.kt == 3.5e7


def test_none_removes_a_key_and_missing_tables_are_made():
    text = (ROOT / "scenes" / "isotropic_paper.toml").read_text()
    v = tomllib.loads(scene_variant(text, {"specimen.aspect": None, "output.every": 2,
                                           "stages.-1.pressures": [1e4, 2e4]}))
    assert "aspect" not in v["specimen"] and v["output"] == {"every": 2}
    assert v["stages"][-1]["pressures"] == [1e4, 2e4]


@pytest.mark.parametrize("changes, words", [
    ({"materials.nothing.kn": 1.0}, "materials.nothing"),
    ({"stages.5.kind": "strain"}, "no entry 5"),
    ({"stages.x.kind": "strain"}, "not a list index"),
    ({"specimen.seed.deeper": 1}, "is a value, not a table"),
    ({"specimen.n_discs": -4}, "n_discs"),
    ({"materials.disc_disc.kn": float("nan")}, "cannot be written"),
    ({"a..b": 1}, "not a dotted key"),
])
def test_bad_variants_are_refused_in_one_line(changes, words):
    text = (ROOT / "scenes" / "isotropic_paper.toml").read_text()
    with pytest.raises(InputError) as e:
        scene_variant(text, changes, src="base.toml", create="materials.nothing.kn" not in changes)
    assert words in str(e.value) and "\n" not in str(e.value)
