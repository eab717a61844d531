"""Scene files: TOML read with the standard library, validated once, into frozen dataclasses.

A scene declares only the parts it needs. Optional sections (`body_force`, `pore_water`)
are None when absent, and nothing downstream computes, stores or reports them then.
Every error is an `InputError` whose one line names the file, the field and the reason.

Units are CGS per unit depth (shared/paper/NOTES.md): lengths [cm], forces [dyn],
stiffnesses [dyn/cm], 2D stresses [dyn/cm]; compression positive.
"""
from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from granular import solvers
from granular.protocols import STAGE_KINDS, stage_undrained
from granular.errors import InputError

_MISSING = object()


class _Table:
    """A TOML table being read: every key must be taken, leftovers are unknown keys."""

    def __init__(self, data, where, src):
        if not isinstance(data, dict):
            raise InputError(f"{src}: [{where}] must be a table, got {type(data).__name__}")
        self.data = dict(data)
        self.where = where
        self.src = src
        self.taken = set()

    def _name(self, key):
        return f"{self.where}.{key}" if self.where else key

    def fail(self, key, why):
        raise InputError(f"{self.src}: {self._name(key)}: {why}")

    def has(self, key):
        return key in self.data

    def get(self, key, kind, default=_MISSING):
        self.taken.add(key)
        if key not in self.data:
            if default is _MISSING:
                # a misspelling of the required key is named as what it is
                near = difflib.get_close_matches(key, [k for k in self.data
                                                       if k not in self.taken], 1, 0.75)
                if near:
                    self.fail(near[0], f"unknown key (did you mean \"{key}\"?)")
                self.fail(key, "missing required field")
            return default
        v = self.data[key]
        if kind is float:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                self.fail(key, f"expected a number, got {_show(v)}")
            v = float(v)
            if not math.isfinite(v):
                self.fail(key, f"must be finite, got {v}")
        elif kind is int:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or \
                    (isinstance(v, float) and not math.isfinite(v)) or int(v) != v:
                self.fail(key, f"expected a whole number, got {_show(v)}")
            v = int(v)
        elif kind is str:
            if not isinstance(v, str):
                self.fail(key, f"expected a string, got {_show(v)}")
        elif kind is bool:
            if not isinstance(v, bool):
                self.fail(key, f"expected true or false, got {_show(v)}")
        elif kind == "floats":
            if not isinstance(v, list) or not v:
                self.fail(key, f"expected a non-empty list of numbers, got {_show(v)}")
            out = []
            for e in v:
                if isinstance(e, bool) or not isinstance(e, (int, float)) or not math.isfinite(e):
                    self.fail(key, f"expected finite numbers, got {_show(e)}")
                out.append(float(e))
            v = tuple(out)
        elif kind == "table":
            v = _Table(v, self._name(key), self.src)
        elif kind == "tables":
            if not isinstance(v, list) or not v:
                self.fail(key, "expected a non-empty list of tables ([[...]] entries)")
            v = [_Table(e, f"{self._name(key)}[{n}]", self.src) for n, e in enumerate(v)]
        return v

    def positive(self, key, default=_MISSING, zero_ok=False):
        v = self.get(key, float, default)
        if v is None:
            return v
        if v < 0 or (v == 0 and not zero_ok):
            self.fail(key, f"must be {'non-negative' if zero_ok else 'positive'}, got {v:g}")
        return v

    def int_in(self, key, lo, hi, default=_MISSING):
        """An integer in [lo, hi]; one line naming the field otherwise."""
        v = self.get(key, int, default)
        if not lo <= v <= hi:
            self.fail(key, f"must be between {lo:,} and {hi:,}, got {v}")
        return v

    def done(self):
        extra = sorted(set(self.data) - self.taken)
        if extra:
            near = difflib.get_close_matches(extra[0], sorted(self.taken), 1, 0.6)
            self.fail(extra[0], "unknown key" + (f" (did you mean \"{near[0]}\"?)" if near
                                                 else ""))


def _show(v):
    s = repr(v)
    return s if len(s) <= 40 else s[:37] + "..."


@dataclass(frozen=True)
class Material:
    """Linear spring contact law parameters of one contact class.

    kn: normal contact stiffness [dyn/cm]; kt: tangential contact stiffness [dyn/cm];
    friction_deg: Coulomb friction angle [deg]; cohesion: c of Eq. 14 [dyn].
    """
    kn: float
    kt: float
    friction_deg: float
    cohesion: float = 0.0

    @property
    def tan_phi(self) -> float:
        return math.tan(math.radians(self.friction_deg))


@dataclass(frozen=True)
class Materials:
    """disc_disc and disc_wall laws; preparation_friction_deg [deg] replaces the disc-disc
    friction during stages marked `friction = "preparation"` (None: the test friction);
    density: of the grains [g/cm^3], needed by the dynamic solvers only (GEM has no mass);
    a disc of radius r has the mass density * pi r^2 per unit depth [g]."""
    disc_disc: Material
    disc_wall: Material
    preparation_friction_deg: float | None = None
    density: float | None = None


@dataclass(frozen=True)
class Specimen:
    """Where the discs come from: a generator with its parameters, or a packing file.

    generator: "polydisperse" or None; n_discs; diameters [cm]; solid_fraction of the
    artificial packing; aspect = height / width; seed; packing: CSV path or None.
    boundary_disc_diameter [cm]: when the boundary is "discs" and the specimen is generated,
    the diameter of the frame of boundary discs laid around it. from_run, from_step: start
    from recorded step `from_step` (0-based, negative from the end) of a run file instead:
    positions, rotations, walls, tangential forces and strains as recorded, whichever
    solver wrote it (so GEM, the DEM and pymunk can start from one state). numbering of a
    generated packing: "placement" (the order of random placement, the paper runs') or
    "cells" (`granular.packing.cell_order`: faster on large packings).
    """
    generator: str | None
    n_discs: int = 0
    diameters: tuple = ()
    solid_fraction: float = 0.0
    aspect: float = 1.0
    seed: int = 0
    packing: Path | None = None
    boundary_disc_diameter: float | None = None
    from_run: Path | None = None
    from_step: int = -1
    numbering: str = "placement"


@dataclass(frozen=True)
class Boundary:
    """kind: "walls" (four straight walls, paper Fig. 5), "discs" (boundary elements with
    the shape of grains, paper Fig. 4, moved by Eq. 16), "periodic" (a fixed periodic
    box: the packing's box, discs meeting their nearest images; relaxation only) or
    "periodic_cell" (the packing's box as a periodic cell that the stages deform: strain
    increments d_eps_x, d_eps_y and the shear d_gamma_xy, or stress targets met between
    relaxations; every grain moved with it)."""
    kind: str = "walls"


@dataclass(frozen=True)
class BodyForce:
    """weight_per_area: submerged weight per unit disc face area [dyn/cm^2] (NOTES.md:
    b = weight_per_area * pi r^2 [dyn]); direction: the unit vector it acts along [-]
    (the paper's -y by default; any direction, e.g. a tilted gravity)."""
    weight_per_area: float
    direction: tuple = (0.0, -1.0)


#: how a [[discs]] table picks its discs: select = "all", "grains" (not boundary discs),
#: "boundary"; ids = [...] (0-based, the packing's order); diameter = d (the discs of that
#: diameter, a generated specimen's size class)
DISC_SELECTORS = ("select", "ids", "diameter")
DISC_SELECT = ("all", "grains", "boundary")


@dataclass(frozen=True)
class DiscSet:
    """One [[discs]] table: what it gives the discs it selects (None: nothing).

    how, which: the selector ("select", "ids" or "diameter") and its value; velocity (2,)
    [cm/s] and omega [rad/s, counter-clockwise]: the initial velocities of a dynamic
    solver (GEM refuses them); fixed_rotation: the discs' rotations are held (a fixture's
    moment takes what the contacts' moments leave); force (2,) [dyn] and moment [dyn cm,
    counter-clockwise]: constant point loads at the centre, added to the body force.
    Later tables replace what earlier ones gave the same disc."""
    how: str
    which: object
    velocity: tuple | None = None
    omega: float | None = None
    fixed_rotation: bool | None = None
    force: tuple | None = None
    moment: float | None = None

    @property
    def moves(self) -> bool:
        """Whether it gives velocities (what a quasi-static solver cannot take)."""
        return (self.velocity is not None and any(self.velocity)) or bool(self.omega)


@dataclass(frozen=True)
class PoreWater:
    """bulk_modulus: Kw of the pore water [dyn/cm^2]."""
    bulk_modulus: float


@dataclass(frozen=True)
class Stage:
    """One stage of the loading programme; `values` holds the kind's own parameters."""
    kind: str
    values: dict
    friction: str = "test"


@dataclass(frozen=True)
class SolverSettings:
    """GEM settings (paper Table 1 names).

    alpha, alpha1, beta, beta1: modification factors of Eqs. 10-12 (alpha' and beta' are
    alpha1 and beta1); accuracy: a of Eq. 15 [dyn]; stress_tol: allowed error of every
    stress-controlled boundary stress [dyn/cm]; max_iter: iteration cap per loading step;
    wall_alpha: relaxation of the stress-controlled wall update; wall_step_max: largest wall
    travel in one iteration [cm]; skin: neighbour-list margin [cm] (None: 0.1 of the
    smallest radius); rcond_tol: reciprocal condition number below which S is singular;
    cycle_guard: lower alpha for the rest of a step when the release is caught in a
    two-cycle (false: the paper's constant alpha, whatever happens).
    divergence_retries: times a loading step whose release diverged is started again from
    its start with alpha lowered by a third (0: the step stops with SolverError at once).
    method: "jacobi", the paper's simultaneous release, or "twolevel", the same release
    with global corrections from the assembled stiffness (gem.twolevel): coarse_every,
    Jacobi iterations between two corrections; coarse_damping, share of the elastic
    diagonal added to the stiffness model [-].
    method "fire": FIRE 2.0 on the paper's release moves (gem.kernels.fire_iterate), with
    fire_dt_start, fire_dt_max, fire_dt_min (dt in units of one release move), fire_f_inc,
    fire_f_dec (dt's factors), fire_a_start, fire_f_a (the mixing and its factor) and
    fire_n_delay (iterations of positive power before dt grows); docs/method.md.
    prepare_with: "method" (every stage with `method`), or "paper": the stages with
    friction = "preparation" (the consolidation) with the paper's Jacobi release as it
    stands (no landing, no affine start), so that the specimen is the paper method's.
    coarse: with "fire", the global corrections of "twolevel" between runs of
    coarse_every FIRE iterations, FIRE starting again from rest after each.
    landing: a grain without contact (case b), and under FIRE one with a single contact
    (case c) too, moves at most to where it first touches a new neighbour or a wall
    (gem.kernels.land_inplace; false: the paper's Eqs. 11 and 12 as they stand).
    predictor: "none", or "affine": a strain-controlled increment moves every free grain
    by the affine map of the increment as well as the boundary (rotations kept).
    name: the solver that runs the scene, one of granular.solvers.SOLVERS: "gem", "dem"
    (dem_reference, settings in [dem]) or "pymunk" ([pymunk]); `gemlab run --solver`
    overrides it. stress_tol, skin and wall_step_max apply to every solver.
    """
    method: str = "jacobi"
    name: str = "gem"
    alpha: float = 0.75
    alpha1: float = 0.5
    beta: float = 20.0
    beta1: float = 20.0
    accuracy: float = 100.0
    stress_tol: float = 25.0
    max_iter: int = 5_000_000
    wall_alpha: float = 0.5
    wall_step_max: float = 1e-3
    skin: float | None = None
    rcond_tol: float = 1e-10
    cycle_guard: bool = True
    divergence_retries: int = 2
    coarse_every: int = 30
    coarse_damping: float = 1e-3
    fire_dt_start: float = 1.0
    fire_dt_max: float = 1.3
    fire_dt_min: float = 0.2
    fire_f_inc: float = 1.1
    fire_f_dec: float = 0.5
    fire_a_start: float = 0.1
    fire_f_a: float = 0.99
    fire_n_delay: int = 5
    landing: bool = False
    predictor: str = "none"
    coarse: bool = False
    prepare_with: str = "method"

    @property
    def release(self) -> str:
        """GEM's release in words, for reports: the method and the options it runs with
        (e.g. "fire, landing, affine start"; "jacobi" alone is the paper's release)."""
        parts = [self.method]
        if self.method == "fire" and self.coarse:
            parts.append("global corrections")
        if self.landing:
            parts.append("landing")
        if self.predictor == "affine":
            parts.append("affine start")
        if self.prepare_with == "paper" and self.method != "jacobi":
            parts.append("preparation by the paper's release")
        return ", ".join(parts)


# GEM's release: the paper's, accelerated by global corrections (gem.twolevel), or FIRE on
# the paper's moves (gem.kernels.fire_iterate)
METHODS = ("jacobi", "twolevel", "fire")
PREDICTORS = ("none", "affine")


def release_keys(method: str, preparation_by_paper: bool = True) -> dict:
    """The [solver] keys of a GEM release as the commands name it (`--method`).

    "jacobi": the paper's release as it stands (no landing, no affine start, its own
    preparation); "fire": FIRE with the landing, and with `preparation_by_paper` its
    preparation stages by the paper's release (solver.prepare_with = "paper": the specimen
    of `gemlab paper` and `gemlab compare` stays the paper's; docs/performance.md,
    "Defaults"), without it FIRE throughout (the comparison suite, whose cases are
    preparation stages); "twolevel": the method alone, the scene's other keys kept."""
    if method not in METHODS:
        raise InputError(f"--method: unknown method \"{method}\" (known: {', '.join(METHODS)})")
    keys = {"method": method}
    if method == "jacobi":
        keys.update(landing=False, predictor="none", prepare_with="method")
    elif method == "fire":
        keys.update(landing=True, prepare_with="paper" if preparation_by_paper else "method")
    return keys


@dataclass(frozen=True)
class Output:
    """What the run file stores: contacts (the per-step contact list), every (record every
    k-th loading step; the last step of each stage is always recorded), energy (the
    paper's energy bookkeeping, Eqs. 21-26, and the DEM's damping energy: false leaves it
    out of the solvers' loops, the record and the reports)."""
    contacts: bool = True
    every: int = 1
    energy: bool = True


@dataclass(frozen=True)
class Scene:
    name: str
    text: str
    path: Path | None
    specimen: Specimen
    materials: Materials
    boundary: Boundary
    body_force: BodyForce | None
    pore_water: PoreWater | None
    stages: tuple
    solver: SolverSettings
    output: Output = field(default_factory=Output)
    # the solvers' own settings the scene has: (table, settings) pairs, e.g. ("dem",
    # DEMSettings(...)); the table of the scene's solver is always there (its defaults
    # when the text has none), another solver's only when the text gives it
    settings: tuple = ()
    discs: tuple = ()  # the [[discs]] tables (DiscSet), in order

    @property
    def moves(self) -> bool:
        """Whether the scene needs a time-stepping solver: initial velocities, or a stage
        of free motion."""
        return any(d.moves for d in self.discs) or \
            any(STAGE_KINDS[s.kind].dynamic for s in self.stages)

    def settings_of(self, table: str):
        """The settings of a solver's own table ("dem", "pymunk"; granular.solvers.tables()),
        or None when the scene has none."""
        return dict(self.settings).get(table)

    def with_settings(self, table: str, value) -> "Scene":
        """The same scene with the settings of `table` replaced by `value`."""
        from dataclasses import replace
        return replace(self, settings=tuple((k, v) for k, v in self.settings if k != table)
                       + ((table, value),))

    def with_solver(self, name: str) -> "Scene":
        """The same scene run by another solver (`gemlab run --solver`); its own table gets
        its defaults when the scene has none."""
        from dataclasses import replace
        k = solvers.kind(name, "--solver")
        if not k.dynamic:
            _quasi_static(f"--solver {name}: {self.path or self.name}", k.name, self.discs,
                          self.stages)
        out = replace(self, solver=replace(self.solver, name=name))
        if k.table is not None and out.settings_of(k.table) is None:
            out = out.with_settings(k.table, solvers.parse_settings(k, None))
        return out

    @property
    def needs_rotation(self) -> bool:
        """Rotations matter only where some contact carries a tangential force."""
        m = self.materials
        return m.disc_disc.kt > 0 or m.disc_wall.kt > 0


def load_scene(path) -> Scene:
    """Read and validate a scene file; relative packing paths are taken from its folder."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{p}: scene file not found") from None
    except OSError as e:
        raise InputError(f"{p}: cannot read scene file ({e.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise InputError(f"{p}: not UTF-8 text (byte {e.start})") from None
    return parse_scene(text, src=str(p), base=p.parent, path=p)


def parse_scene(text: str, src: str = "<scene>", base: Path | None = None,
                path: Path | None = None) -> Scene:
    """Validate scene TOML text; see docs/scene.md for every field."""
    try:  # NOTE: a byte-order mark (some editors write one) is read past
        return _parse_scene(text.removeprefix("\ufeff"), src, base, path)
    except RecursionError:
        raise InputError(f"{src}: arrays or tables nested too deep to read (a scene's "
                         "values are numbers, strings, short lists and tables)") from None


def _parse_scene(text: str, src: str, base: Path | None, path: Path | None) -> Scene:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{src}: not valid TOML ({str(e).splitlines()[0]})") from None
    top = _Table(data, "", src)
    sc = top.get("scene", "table", None)
    name = "scene"
    if sc is not None:
        name = sc.get("name", str, "scene")
        sc.get("description", str, "")
        sc.done()
    specimen = _specimen(top.get("specimen", "table"), base)
    materials = _materials(top.get("materials", "table"))
    boundary = _boundary(top.get("boundary", "table", None))
    bf = top.get("body_force", "table", None)
    body = None
    if bf is not None:
        body = BodyForce(bf.positive("weight_per_area", zero_ok=True),
                         _direction(bf) if bf.has("direction") else (0.0, -1.0))
        bf.done()
    discs = tuple(_discs(t) for t in top.get("discs", "tables", []))
    pw = top.get("pore_water", "table", None)
    water = None
    if pw is not None:
        water = PoreWater(pw.positive("bulk_modulus"))
        pw.done()
    stages = tuple(_stage(t) for t in top.get("stages", "tables"))
    solver = _solver(top.get("solver", "table", None))
    own = []  # the solvers' own tables: the scene's solver's always, others when given
    for table, k in solvers.tables().items():
        t = top.get(table, "table", None)
        if t is not None or solver.name == k.name:
            own.append((table, solvers.parse_settings(k, t)))
    out = top.get("output", "table", None)
    output = Output()
    if out is not None:
        output = Output(out.get("contacts", bool, True), out.get("every", int, 1),
                        out.get("energy", bool, True))
        if output.every < 1:
            out.fail("every", f"must be at least 1, got {output.every}")
        out.done()
    top.done()
    if boundary.kind == "discs":
        if specimen.generator is not None and specimen.boundary_disc_diameter is None:
            raise InputError(f"{src}: specimen.boundary_disc_diameter: required when "
                             "boundary.kind is \"discs\" and the specimen is generated")
        for n, s in enumerate(stages):
            if not STAGE_KINDS[s.kind].strain:
                raise InputError(f"{src}: stages[{n}].kind: boundary discs are moved by strain "
                                 f"control only (Eq. 16); \"{s.kind}\" needs walls")
    if boundary.kind == "periodic":
        # NOTE: the periodic box is fixed (a relaxation cell for benchmarks and studies)
        for n, s in enumerate(stages):
            v = s.values
            moves = v.get("d_eps_x", 0.0) or v.get("d_eps_y", 0.0)
            if not STAGE_KINDS[s.kind].strain or moves:
                raise InputError(f"{src}: stages[{n}]: a periodic box is fixed; only \"strain\" "
                                 "stages with d_eps_x = d_eps_y = 0 (relaxation) can run in it "
                                 "(boundary.kind = \"periodic_cell\" deforms)")
    if boundary.kind == "periodic" and (body is not None or water is not None):
        raise InputError(f"{src}: boundary.kind: a periodic box takes no "
                         f"{'[body_force]' if body is not None else '[pore_water]'}")
    if boundary.kind == "periodic_cell" and body is not None:
        raise InputError(f"{src}: boundary.kind: a periodic cell takes no [body_force] (a "
                         "weight has no floor to rest on)")
    if boundary.kind != "periodic_cell":  # what shears a periodic cell needs one
        for n, s in enumerate(stages):
            if STAGE_KINDS[s.kind].cell_shear:
                raise InputError(f"{src}: stages[{n}].kind: \"{s.kind}\" shears a periodic "
                                 f"cell; it needs boundary.kind = \"periodic_cell\", got "
                                 f"\"{boundary.kind}\"")
            if "d_gamma_xy" in s.values:
                raise InputError(f"{src}: stages[{n}].d_gamma_xy: a shear of the cell needs "
                                 f"boundary.kind = \"periodic_cell\", got \"{boundary.kind}\"")
    if any(s.friction == "preparation" for s in stages) and materials.preparation_friction_deg is None:
        raise InputError(f"{src}: materials.preparation_friction_deg: required by a stage with "
                         "friction = \"preparation\"")
    undrained = [n for n, s in enumerate(stages) if stage_undrained(s)]
    if undrained and water is None:
        raise InputError(f"{src}: stages[{undrained[0]}].kind: an undrained stage needs the "
                         "scene's [pore_water] (bulk_modulus)")
    if water is not None and not undrained:
        raise InputError(f"{src}: pore_water: declared, but no stage is undrained; remove it or "
                         "add an undrained_shear stage")
    k = solvers.kind(solver.name)
    if not k.dynamic:
        _quasi_static(src, k.name, discs, stages)
    return Scene(name, text, path, specimen, materials, boundary, body, water, stages, solver,
                 output, tuple(own), discs)


def _quasi_static(src, name: str, discs, stages) -> None:
    """Refuse what a quasi-static solver (GEM) cannot run, in one line: initial
    velocities, and stages of free motion."""
    for n, d in enumerate(discs):
        if d.moves:
            raise InputError(f"{src}: discs[{n}]: {name} is quasi-static and has no "
                             "velocities; initial velocities need a dynamic solver "
                             "(solver.name = \"dem\" or \"pymunk\", or --solver dem)")
    for n, s in enumerate(stages):
        if STAGE_KINDS[s.kind].dynamic:
            raise InputError(f"{src}: stages[{n}].kind: \"{s.kind}\" is free motion in time; "
                             f"{name} is quasi-static (solver.name = \"dem\" or \"pymunk\", or "
                             "--solver dem)")


def _pair(t: _Table, key: str) -> tuple:
    v = t.get(key, "floats")
    if len(v) != 2:
        t.fail(key, f"expected two numbers [x, y], got {len(v)}")
    return v


def _direction(t: _Table) -> tuple:
    """A body force's direction: any non-zero vector, kept as its unit vector."""
    dx, dy = _pair(t, "direction")
    n = math.hypot(dx, dy)
    if n == 0.0:
        t.fail("direction", "must not be the zero vector")
    return (dx / n, dy / n)


def _discs(t: _Table) -> DiscSet:
    """One [[discs]] table: a selector and what it gives its discs (docs/scene.md)."""
    given = [k for k in DISC_SELECTORS if t.has(k)]
    if len(given) != 1:
        t.fail("select", "give one of select = \"all\" | \"grains\" | \"boundary\", "
               f"ids = [...] or diameter = d{'' if not given else ', not ' + ' and '.join(given)}")
    how = given[0]
    if how == "select":
        which = t.get("select", str)
        if which not in DISC_SELECT:
            t.fail("select", f"must be one of {', '.join(DISC_SELECT)}, got \"{which}\"")
    elif how == "ids":
        v = t.get("ids", "floats")
        if any(i < 0 or i != int(i) for i in v):
            t.fail("ids", "expected disc numbers: whole numbers >= 0 (the packing's order)")
        which = tuple(sorted(set(int(i) for i in v)))
    else:
        which = t.positive("diameter")
    out = DiscSet(
        how, which,
        velocity=_pair(t, "velocity") if t.has("velocity") else None,
        omega=t.get("omega", float, None),
        fixed_rotation=t.get("fixed_rotation", bool, None),
        force=_pair(t, "force") if t.has("force") else None,
        moment=t.get("moment", float, None))
    t.done()
    if all(getattr(out, k) is None for k in ("velocity", "omega", "fixed_rotation", "force",
                                               "moment")):
        t.fail("velocity", "gives the discs nothing: give velocity, omega, fixed_rotation, "
               "force or moment")
    return out


def _specimen(t: _Table, base) -> Specimen:
    if t.has("from_run"):
        f = Path(t.get("from_run", str))
        if base is not None and not f.is_absolute():
            f = base / f
        k = t.get("from_step", int, -1)
        _no_generator(t, "from_run")
        t.done()
        return Specimen(None, from_run=f, from_step=k)
    if t.has("packing"):
        f = Path(t.get("packing", str))
        if base is not None and not f.is_absolute():
            f = base / f
        bd = t.get("boundary_disc_diameter", float, None)
        _no_generator(t, "packing")
        t.done()
        return Specimen(None, packing=f, boundary_disc_diameter=bd)
    gen = t.get("generator", str)
    if gen != "polydisperse":
        t.fail("generator", f"unknown generator \"{gen}\" (known: polydisperse; or give packing = \"file.csv\")")
    n = t.get("n_discs", int)
    if n < 1:
        t.fail("n_discs", f"must be at least 1, got {n}")
    if n > 2_000_000:
        t.fail("n_discs", f"at most 2,000,000 discs, got {n}")
    d = t.get("diameters", "floats")
    if any(v <= 0 for v in d):
        t.fail("diameters", "every diameter must be positive")
    sf = t.get("solid_fraction", float)
    if not 0 < sf <= 0.7:
        t.fail("solid_fraction", f"must be in (0, 0.7] for random placement, got {sf:g}")
    aspect = t.positive("aspect", 1.0)
    seed = t.get("seed", int)
    if seed < 0:
        t.fail("seed", f"must be non-negative, got {seed}")
    bd = t.get("boundary_disc_diameter", float, None)
    if bd is not None and bd <= 0:
        t.fail("boundary_disc_diameter", f"must be positive, got {bd:g}")
    numbering = t.get("numbering", str, "placement")
    if numbering not in NUMBERINGS:
        t.fail("numbering", f"unknown numbering \"{numbering}\" (known: "
                            f"{', '.join(NUMBERINGS)})")
    t.done()
    return Specimen(gen, n, d, sf, aspect, seed, None, bd, numbering=numbering)


def _no_generator(t: _Table, given: str) -> None:
    """A specimen given by a file takes none of the generator's keys: say so, rather than
    call them unknown."""
    if given == "from_run" and t.has("packing"):
        t.fail("packing", f"the specimen is given by from_run = \"{t.data[given]}\"; give "
                          "from_run or packing, not both")
    gen = [k for k in GENERATOR_KEYS if t.has(k)]
    if gen:
        one = len(gen) == 1
        t.fail(gen[0], f"the specimen is given by {given} = \"{t.data[given]}\"; a specimen "
                       f"is either a file or generated, and {', '.join(gen)} "
                       f"{'is' if one else 'are'} the generator's (remove "
                       f"{'it' if one else 'them'}, or {given})")


#: the keys of a generated specimen (`_specimen`)
GENERATOR_KEYS = ("generator", "n_discs", "diameters", "solid_fraction", "aspect", "seed",
                  "numbering")
NUMBERINGS = ("placement", "cells")  # of a generated packing's discs (Specimen)


def _material(t: _Table) -> Material:
    kn = t.positive("kn")
    kt = t.positive("kt", zero_ok=True)
    phi = t.get("friction_deg", float)
    if not 0 <= phi < 90:
        t.fail("friction_deg", f"must be in [0, 90), got {phi:g}")
    c = t.positive("cohesion", 0.0, zero_ok=True)
    t.done()
    return Material(kn, kt, phi, c)


def _materials(t: _Table) -> Materials:
    dd = _material(t.get("disc_disc", "table"))
    dw = _material(t.get("disc_wall", "table"))
    prep = t.get("preparation_friction_deg", float, None)
    if prep is not None and not 0 <= prep < 90:
        t.fail("preparation_friction_deg", f"must be in [0, 90), got {prep:g}")
    rho = t.positive("density", None)
    if rho is not None and rho > 100:
        t.fail("density", f"must be at most 100 g/cm^3, got {rho:g}")
    t.done()
    return Materials(dd, dw, prep, rho)


def _boundary(t: _Table | None) -> Boundary:
    if t is None:
        return Boundary()
    kind = t.get("kind", str, "walls")
    if kind not in ("walls", "discs", "periodic", "periodic_cell"):
        t.fail("kind", "must be \"walls\", \"discs\", \"periodic\" or \"periodic_cell\", "
               f"got \"{kind}\"")
    t.done()
    return Boundary(kind)


def _stage(t: _Table) -> Stage:
    kind = t.get("kind", str)
    if kind not in STAGE_KINDS:
        t.fail("kind", f"unknown stage kind \"{kind}\" (known: {', '.join(STAGE_KINDS)})")
    friction = t.get("friction", str, "test")
    if friction not in ("test", "preparation"):
        t.fail("friction", f"must be \"test\" or \"preparation\", got \"{friction}\"")
    v = STAGE_KINDS[kind].parse(t)
    t.done()
    return Stage(kind, v, friction)


def _solver(t: _Table | None) -> SolverSettings:
    if t is None:
        return SolverSettings()
    d = SolverSettings()
    method = t.get("method", str, d.method)
    if method not in METHODS:
        t.fail("method", f"unknown method \"{method}\" (known: {', '.join(METHODS)})")
    name = t.get("name", str, d.name)
    if name not in solvers.SOLVERS:
        t.fail("name", f"unknown solver \"{name}\" (known: {', '.join(solvers.SOLVERS)})")
    vals = {}
    for key in ("alpha", "alpha1", "beta", "beta1", "accuracy", "stress_tol", "wall_alpha",
                "wall_step_max", "rcond_tol"):
        vals[key] = t.positive(key, getattr(d, key))
    for key in ("alpha", "alpha1", "wall_alpha"):
        if vals[key] > 1.5:
            t.fail(key, f"must be at most 1.5 (the release diverges above about 1), got {vals[key]:g}")
    skin = t.positive("skin", None)
    guard = t.get("cycle_guard", bool, d.cycle_guard)
    retries = t.int_in("divergence_retries", 0, 10, d.divergence_retries)
    mi = t.get("max_iter", int, d.max_iter)
    if mi < 1:
        t.fail("max_iter", f"must be at least 1, got {mi}")
    every = t.get("coarse_every", int, d.coarse_every)
    if not 1 <= every <= 100_000:
        t.fail("coarse_every", f"must be between 1 and 100000 iterations, got {every}")
    damping = t.positive("coarse_damping", d.coarse_damping)
    fire = {k: t.positive(k, getattr(d, k)) for k in
            ("fire_dt_start", "fire_dt_max", "fire_dt_min", "fire_f_inc", "fire_f_dec",
             "fire_a_start", "fire_f_a")}
    for k in ("fire_f_dec", "fire_a_start", "fire_f_a"):
        if fire[k] >= 1.0:
            t.fail(k, f"must be below 1, got {fire[k]:g}")
    if fire["fire_f_inc"] < 1.0:
        t.fail("fire_f_inc", f"must be at least 1, got {fire['fire_f_inc']:g}")
    if not fire["fire_dt_min"] <= fire["fire_dt_start"] <= fire["fire_dt_max"]:
        t.fail("fire_dt_start", "must lie between fire_dt_min and fire_dt_max, got "
               f"{fire['fire_dt_min']:g} <= {fire['fire_dt_start']:g} <= {fire['fire_dt_max']:g} false")
    if fire["fire_dt_max"] > 2.0:
        t.fail("fire_dt_max", f"must be at most 2 (FIRE is unstable above about 1.6 release "
               f"moves), got {fire['fire_dt_max']:g}")
    fire["fire_n_delay"] = t.int_in("fire_n_delay", 0, 1000, d.fire_n_delay)
    landing = t.get("landing", bool, d.landing)
    coarse = t.get("coarse", bool, d.coarse)
    prepare_with = t.get("prepare_with", str, d.prepare_with)
    if prepare_with not in ("method", "paper"):
        t.fail("prepare_with", f"must be \"method\" or \"paper\", got \"{prepare_with}\"")
    if coarse and method != "fire":
        t.fail("coarse", f"applies to method \"fire\" (\"twolevel\" always corrects; "
               f"\"jacobi\" never), got method \"{method}\"")
    predictor = t.get("predictor", str, d.predictor)
    if predictor not in PREDICTORS:
        t.fail("predictor", f"unknown predictor \"{predictor}\" (known: {', '.join(PREDICTORS)})")
    t.done()
    return SolverSettings(method=method, name=name, max_iter=mi, skin=skin, cycle_guard=guard,
                          divergence_retries=retries, coarse_every=every, coarse_damping=damping,
                          landing=landing, predictor=predictor, coarse=coarse,
                          prepare_with=prepare_with, **fire,
                          **vals)


