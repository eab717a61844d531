"""docs/runfile.md names every per-step scalar a run can record."""
from pathlib import Path

from granular.record import (ENERGY_SCALARS, ENERGY_WATER_SCALARS, SCALARS, SOLVER_SCALARS,
                             WATER_SCALARS)


def test_every_recorded_scalar_is_documented():
    doc = (Path(__file__).resolve().parents[2] / "docs" / "runfile.md").read_text()
    names = set(SCALARS) | set(ENERGY_SCALARS) | set(ENERGY_WATER_SCALARS) | set(WATER_SCALARS)
    for fields in SOLVER_SCALARS.values():
        names |= set(fields)
    missing = sorted(n for n in names if f"| `{n}` |" not in doc)
    assert not missing, missing
