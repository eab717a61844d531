"""docs/runfile.md names every per-step scalar a run can record: the shared ones and each
registered solver's own (granular.solvers), with the unit its type declares."""
from pathlib import Path

from granular.record import (CELL_SCALARS, ENERGY_SCALARS, ENERGY_WATER_SCALARS, SCALARS,
                             WATER_SCALARS)
from granular.solvers import SOLVERS, stats_type

DOC = (Path(__file__).resolve().parents[2] / "docs" / "runfile.md").read_text()


def test_every_recorded_scalar_is_documented():
    names = set(SCALARS) | set(ENERGY_SCALARS) | set(ENERGY_WATER_SCALARS) | set(WATER_SCALARS) \
        | set(CELL_SCALARS)
    for k in SOLVERS.values():
        names |= set(stats_type(k).COLUMNS)
    missing = sorted(n for n in names if f"| `{n}` |" not in DOC)
    assert not missing, missing


def test_each_solvers_columns_are_documented_with_their_unit():
    for k in SOLVERS.values():
        for name, (unit, _meaning, _dtype) in stats_type(k).COLUMNS.items():
            assert f"| `{name}` | {unit} |" in DOC, (k.name, name, unit)
