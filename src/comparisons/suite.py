"""The stiff and extreme cases (issue 5, item 5): scenes that every solver runs.

Each `Case` is a small scene (about 40 discs; the 1:10 case more) whose programme
consolidates a packing isotropically to sigma_0 in two steps and, for the pore-water
cases, adds two undrained (or constant-volume) shear steps. Every case varies one thing
from the base case, which has the paper's material (kn / sigma_0 = 667, kt / kn = 0.7,
25 deg, Kw = 1e10 dyn/cm^2). `Case.expected` lists, before anything is run, the solvers
that are expected to stop on the case and why: a method's known limit, not a bug. Any
other stop is a failure of the suite, and the report says so.

    >>> from comparisons.suite import CASES, write_case              # doctest: +SKIP
    >>> path = write_case(CASES[0], "suite/")                          # a scene file
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from granular.packing import Packing, polydisperse, write_csv
from granular.scene import release_keys
from granular.variant import write_scene

__all__ = ["Case", "CASES", "SIGMA0", "write_case", "packing_for"]

SIGMA0 = 1.5e5          # [dyn/cm], the paper's confining stress
KN_PAPER = 1e8          # [dyn/cm]
N_DISCS = 40
# GEM's cap a loading step, the same in every case. NOTE: it was 2e6 until the suite
# showed that the Jacobi release needs 5.1e6 iterations at kn / sigma_0 = 1e4 (a mechanism,
# below); the cap is a budget, not a tolerance: a step that converges meets the same a.
GEM_MAX_ITER = 20_000_000


@dataclass(frozen=True)
class Case:
    """One case: `vary` names what differs from the base case; packing: "poly" (the
    paper's three sizes), "hex" (monodisperse hexagonal crystal), "size10" (sizes 1:10),
    "loose" (random placement at solid fraction 0.45, consolidated with 45 deg),
    "rattlers" (the poly packing plus small discs in its voids, free or on one contact);
    consolidated: start from the base case's packing consolidated by GEM with the paper's
    kn (the stiffness cases: so that they measure how a solver copes with the stiffness,
    not how long it takes to compact a loose packing at moves of about a / kn);
    wall_kt: False gives the frictionless walls kt = 0, the other reading of a frictionless
    wall (NOTES.md): they carry no tangential force either way, but GEM's S then has no
    tangential stiffness from them;
    expected: {solver: reason} for the solvers that are expected to stop."""
    name: str
    vary: str
    packing: str = "poly"
    kn_over_s0: float = KN_PAPER / SIGMA0
    kt_over_kn: float = 0.7
    friction_deg: float = 25.0
    preparation_deg: float | None = None
    shear: str | None = None        # None, "undrained" or "constant_volume"
    kw: float = 1e10
    consolidated: bool = False      # start from the base case consolidated by GEM
    wall_kt: bool = True            # frictionless walls keep kt (the paper's reading)
    expected: dict = field(default_factory=dict)


_GEM_STIFF = (
    "a method's cost, not a bug: the Jacobi release moves a grain by about alpha S^-1 F "
    "an iteration, S proportional to kn, so it carries a mechanism at a speed proportional "
    "to 1 / kn (tests/comparisons/test_mechanism_cost.py: iterations x 10 for kn x 10, the "
    "DEM's time steps x sqrt(10)). Stiffened 1,500 times from the consolidated base, the "
    "packing springs back by its old overlaps and opens a mechanism: disc 14 on discs 19 "
    "and 21, which stand on the frictionless bottom wall and spread along it. Measured in "
    "the stalled step: disc 21 closes its 0.22 cm gap to disc 31, the first support, at "
    "3.2e-10 cm an iteration, some 7e8 iterations, 35 times GEM_MAX_ITER; max |F| stays "
    "at 144 dyn. It stops with ConvergenceError. kt = 0 on the walls (case "
    "kn_1e6_wall_kt0) does not resist the spreading and meets a support sooner: 1.2e7 iterations")
_PYMUNK_UNDRAINED = ("pymunk's rigid contacts cannot carry the undrained test's volume "
                     "changes; it refuses the scene (InputError)")

CASES = [
    Case("base", "the paper's material"),
    Case("kn_1e2", "kn / sigma_0 = 1e2 (soft: overlaps of 1% of d), from the consolidated "
         "base", kn_over_s0=1e2, consolidated=True),
    Case("kn_1e4", "kn / sigma_0 = 1e4, from the consolidated base", kn_over_s0=1e4,
         consolidated=True),
    Case("kn_1e6", "kn / sigma_0 = 1e6 (stiff: overlaps of 1e-6 d), from the consolidated "
         "base", kn_over_s0=1e6, consolidated=True, expected={"gem": _GEM_STIFF}),
    Case("kn_1e4_wall_kt0", "kn / sigma_0 = 1e4 with kt = 0 on the frictionless walls",
         kn_over_s0=1e4, consolidated=True, wall_kt=False),
    Case("kn_1e6_wall_kt0", "kn / sigma_0 = 1e6 with kt = 0 on the frictionless walls",
         kn_over_s0=1e6, consolidated=True, wall_kt=False),
    Case("kt_0", "kt / kn = 0 (no tangential stiffness: S singular)", kt_over_kn=0.0),
    Case("kt_0.1", "kt / kn = 0.1", kt_over_kn=0.1),
    Case("kt_1", "kt / kn = 1", kt_over_kn=1.0),
    Case("kw_1e8", "undrained, Kw = 1e8 dyn/cm^2", shear="undrained", kw=1e8,
         expected={"pymunk": _PYMUNK_UNDRAINED}),
    Case("kw_1e10", "undrained, Kw = 1e10 (the paper's)", shear="undrained", kw=1e10,
         expected={"pymunk": _PYMUNK_UNDRAINED}),
    Case("kw_1e12", "undrained, Kw = 1e12", shear="undrained", kw=1e12,
         expected={"pymunk": _PYMUNK_UNDRAINED}),
    Case("kw_1e14", "undrained, Kw = 1e14 (water stiffer than the grains)", shear="undrained",
         kw=1e14, expected={"pymunk": _PYMUNK_UNDRAINED}),
    Case("constant_volume", "constant-volume shear (Kw -> infinity)", shear="constant_volume"),
    Case("friction_0", "friction 0 between discs", friction_deg=0.0),
    Case("friction_89", "friction 89 deg between discs", friction_deg=89.0),
    Case("hex_crystal", "monodisperse hexagonal crystal (degenerate)", packing="hex"),
    Case("rattlers", "rattlers and one-contact grains", packing="rattlers"),
    Case("size_1_10", "size ratio 1:10", packing="size10"),
    Case("very_loose", "very loose packing (45 deg while consolidated)", packing="loose",
         preparation_deg=45.0),
]


def _rsa(box, diameters, rng, x=None, r=None, attempts=20000):
    """Random sequential addition of discs of the given diameters (in order) into box,
    beside the discs (x, r) already there; discs that find no place are left out."""
    xs = [] if x is None else list(map(tuple, x))
    rs = [] if r is None else list(r)
    x0, x1, y0, y1 = box
    for d in diameters:
        rad = 0.5 * d
        for _ in range(attempts):
            p = (rng.uniform(x0 + rad, x1 - rad), rng.uniform(y0 + rad, y1 - rad))
            if not xs:
                break
            X = np.asarray(xs)
            if np.all(np.hypot(X[:, 0] - p[0], X[:, 1] - p[1]) >= np.asarray(rs) + rad):
                break
        else:
            continue
        xs.append(p)
        rs.append(rad)
    return np.asarray(xs), np.asarray(rs)


def packing_for(case: Case, seed: int = 1) -> Packing:
    """The case's packing (deterministic in `seed`)."""
    rng = np.random.default_rng(seed)
    if case.packing == "poly":
        return polydisperse(N_DISCS, (0.6, 0.9, 1.2), solid_fraction=0.55, seed=seed)
    if case.packing == "loose":
        return polydisperse(N_DISCS, (0.6, 0.9, 1.2), solid_fraction=0.45, seed=seed)
    if case.packing == "hex":
        d, cols, rows = 1.0, 6, 7
        h = d * np.sqrt(3.0) / 2.0
        x = np.array([[0.5 * d + c * d + 0.5 * d * (k % 2), 0.5 * d + k * h]
                      for k in range(rows) for c in range(cols)])
        box = (0.0, (cols + 0.5) * d, 0.0, (rows - 1) * h + d)
        return Packing(x, np.full(len(x), 0.5 * d), np.zeros(len(x), bool), box)
    if case.packing == "rattlers":
        base = polydisperse(N_DISCS, (0.6, 0.9, 1.2), solid_fraction=0.55, seed=seed)
        x, r = _rsa(base.box, [0.25] * 10, rng, base.x, base.r)
        return Packing(x, r, np.zeros(len(r), bool), base.box)
    if case.packing == "size10":
        L = 6.0
        x, r = _rsa((0.0, L, 0.0, L), [1.2] * 10 + [0.12] * 300, rng)
        return Packing(x, r, np.zeros(len(r), bool), (0.0, L, 0.0, L))
    raise ValueError(f"unknown packing {case.packing!r}")


def _g(x) -> float:
    """x to 6 significant digits, as the suite's scenes have always written their values."""
    return float(f"{x:g}")


def expected_stop(case: Case, solver: str, method: str = "jacobi") -> str:
    """Why `solver` is listed to stop on `case` ("" when it is not). A stop listed for
    "gem" is the paper's (Jacobi) release's: under another release GEM is listed to stop
    only where the case names that release ("gem:fire")."""
    key = solver if solver != "gem" or method == "jacobi" else f"gem:{method}"
    return case.expected.get(key, "")


def scene_text(case: Case, packing_file: str | None, base_run=None,
               method: str | None = None) -> str:
    """The case's scene (TOML, granular.variant.write_scene): from the packing CSV, or from
    the last step of `base_run` (the consolidated base case) when the case says so; GEM's
    release `method` throughout (granular.scene.release_keys, the cases being preparation
    stages: no preparation by the paper's release), the scene's default when None."""
    kn = case.kn_over_s0 * SIGMA0
    kt = case.kt_over_kn * kn
    prep = case.preparation_deg if case.preparation_deg is not None else case.friction_deg
    stages = [{"kind": "isotropic", "friction": "preparation",
               "pressures": [_g(SIGMA0 / 2), _g(SIGMA0)]}]
    if case.shear == "undrained":
        stages.append({"kind": "undrained_shear", "p": _g(SIGMA0), "q": [2.5e3, 5e3]})
    elif case.shear == "constant_volume":
        stages.append({"kind": "constant_volume_shear", "q": [2.5e3, 5e3]})
    data = {
        "scene": {"name": f"suite_{case.name}", "description": case.vary},
        "specimen": ({"from_run": str(Path(base_run).resolve())} if case.consolidated
                     else {"packing": packing_file}),
        "materials": {
            "disc_disc": {"kn": _g(kn), "kt": _g(kt), "friction_deg": _g(case.friction_deg)},
            "disc_wall": {"kn": _g(kn), "kt": _g(kt if case.wall_kt else 0.0),
                          "friction_deg": 0.0},
            "preparation_friction_deg": _g(prep),
            "density": 2.53},
        "body_force": {"weight_per_area": 1.5e3},
        "boundary": {"kind": "walls"},
    }
    if case.shear == "undrained":
        data["pore_water"] = {"bulk_modulus": _g(case.kw)}
    data["stages"] = stages
    data["solver"] = {"accuracy": 100.0, "stress_tol": 25.0, "max_iter": GEM_MAX_ITER}
    if method is not None:
        data["solver"].update(release_keys(method, preparation_by_paper=False))
    data["dem"] = {"max_steps": 10_000_000}
    data["pymunk"] = {"max_steps": 400_000}
    return write_scene(data, header=f"suite case {case.name}: {case.vary} (comparisons.suite)")


def write_case(case: Case, folder, seed: int = 1, base_run=None,
               method: str | None = None) -> Path:
    """Write the case's packing CSV (or, for a consolidated case, refer to `base_run`, the
    base case's run file) and scene file into `folder`; returns the scene path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if case.consolidated:
        if base_run is None:
            raise ValueError(f"case {case.name}: needs the consolidated base case's run file")
        text = scene_text(case, None, base_run, method)
    else:
        write_csv(folder / f"{case.name}.csv", packing_for(case, seed))
        text = scene_text(case, f"{case.name}.csv", method=method)
    path = folder / f"{case.name}.toml"
    path.write_text(text)
    return path
