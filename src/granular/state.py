"""The assembly state, and the state of a packing.

`State` holds everything needed to go on from a loading step: positions, rotations, the
pair list with tangential history, the walls, the accumulated strain and counters.
Functions that change a state in place say so with `_inplace` in their name. The states a
run starts from (a scene's first, another run's recorded step, the exact state after a
recorded step) are built in `granular.start`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from granular import packing as packing_mod, solvers
from granular.arrays import contacts_of
from granular.boundary.kernels import strain_move
from granular.contact.kernels import cell_affine_move
from granular.contact.law import law_table
from granular.contact.pairs import Pairs, rebuild
from granular.errors import InputError
from granular.scene import Scene

N_WALLS = 4
WALL_NAMES = ("left", "right", "bottom", "top")
#: the periodic boundaries: a fixed box, and a cell that the stages deform
PERIODIC_KINDS = ("periodic", "periodic_cell")


@dataclass
class State:
    """Assembly state.

    x: (N, 2) centres [cm]; w: (N,) rotations, counter-clockwise [rad]; r: (N,) radii [cm];
    kinematic: (N,) bool, boundary discs moved by the boundary control (paper Fig. 4);
    body: (N, 3) the constant loads on each grain in GEM's generalised forces (b_x, b_y,
    m / r) [dyn]: the body force and the scene's point forces, and the point moment m
    [dyn cm] over the radius (the force conjugate to the DOF r dw); fixed: (N,) bool,
    rotations held (scene [[discs]] fixed_rotation); wall_pos: (4,) inside faces of the left, right, bottom and
    top walls [cm] (zeros, unused, when the boundary is discs); has_walls: the four-wall box;
    pairs: candidate contacts with history; eps: (2,) axis strains eps_x, eps_y
    (logarithmic, compression positive) [-]; step: loading steps completed; centre: (2,)
    centre of the boundary at the start, the origin of Eq. 16 and 19 [cm]; water: None for a
    dry scene, else (Kw [dyn/cm^2], A_solid [cm^2], V_ref [cm^2] the void area where u = 0,
    NaN while drained, u [dyn/cm^2] the pore pressure); friction: the law the contact forces
    obey ("test" or "preparation", None before the first step), so that a solver resets
    them only when the law changes; v: (N, 2) velocities [cm/s], om: (N,) angular
    velocities [rad/s] and wall_vel: (4,) wall velocities [cm/s] of the time-stepping
    solvers (None: at rest, and for GEM, which has none). period: (Lx, Ly, tilt) of a
    periodic box or cell [cm] (cell vectors a1 = (Lx, 0), a2 = (tilt, Ly)), zeros when
    there is none; cell: the periodic cell deforms (boundary.kind = "periodic_cell"), its
    h = [a1 a2] changed by the stages; gamma_xy: the cell's shear strain, the
    tilt over the height accumulated through the tilt's remaps [-].
    """
    x: np.ndarray
    w: np.ndarray
    r: np.ndarray
    kinematic: np.ndarray
    body: np.ndarray
    wall_pos: np.ndarray
    has_walls: bool
    pairs: Pairs
    eps: np.ndarray
    step: int
    centre: np.ndarray
    water: np.ndarray | None = None
    period: np.ndarray = None  # (Lx, Ly, tilt) of a periodic cell [cm], zeros for none
    friction: str | None = None
    v: np.ndarray | None = None
    om: np.ndarray | None = None
    wall_vel: np.ndarray | None = None
    cell: bool = False
    gamma_xy: float = 0.0
    fixed: np.ndarray | None = None

    def __post_init__(self):
        if self.body.shape[1] == 2:  # forces alone: no moment
            self.body = np.column_stack((self.body, np.zeros(len(self.body))))
        if self.fixed is None:
            self.fixed = np.zeros(len(self.r), bool)
        if self.period is None:
            self.period = np.zeros(3)
        elif len(self.period) == 2:  # (Lx, Ly) of a rectangular box
            self.period = np.append(np.asarray(self.period, float), 0.0)

    @property
    def h(self) -> np.ndarray:
        """(2, 2) the periodic cell's matrix, columns its vectors a1, a2 [cm]."""
        return np.array([[self.period[0], self.period[2]], [0.0, self.period[1]]])

    @property
    def periodic(self) -> bool:
        return bool(self.period[0] > 0.0)

    @property
    def n(self) -> int:
        return self.x.shape[0]

    def box_size(self) -> tuple[float, float]:
        """(W, H) of the wall box [cm]."""
        return (self.wall_pos[1] - self.wall_pos[0], self.wall_pos[3] - self.wall_pos[2])

    def area(self) -> float:
        """Area A of the region inside the boundary [cm^2] (Eq. 18): the wall box, or the
        polygon through the boundary discs' centres (convex hull)."""
        if self.has_walls or self.periodic:
            W, H = self.box_size()
            return W * H
        return hull_area(self.x[self.kinematic])


def hull_area(pts: np.ndarray) -> float:
    """Area of the convex hull of points [cm^2]."""
    from scipy.spatial import ConvexHull
    return float(ConvexHull(pts).volume)


def default_skin(r: np.ndarray) -> float:
    """Neighbour-list skin [cm]: a fifth of the smallest radius."""
    return 0.2 * float(r.min())


def frame_discs(box, diameter: float) -> np.ndarray:
    """Centres of a closed frame of touching boundary discs just outside a box [cm]."""
    x0, x1, y0, y1 = box
    h = diameter / 2.0
    xs0, xs1, ys0, ys1 = x0 - h, x1 + h, y0 - h, y1 + h
    nx = max(1, math.ceil((xs1 - xs0) / diameter))
    ny = max(1, math.ceil((ys1 - ys0) / diameter))
    bottom = [(xs0 + (xs1 - xs0) * k / nx, ys0) for k in range(nx)]
    right = [(xs1, ys0 + (ys1 - ys0) * k / ny) for k in range(ny)]
    top = [(xs1 - (xs1 - xs0) * k / nx, ys1) for k in range(nx)]
    left = [(xs0, ys1 - (ys1 - ys0) * k / ny) for k in range(ny)]
    return np.array(bottom + right + top + left)


def specimen_packing(scene: Scene) -> packing_mod.Packing:
    """The scene's packing: generated, or read from its CSV file."""
    sp = scene.specimen
    if sp.packing is not None:
        return packing_mod.read_csv(sp.packing)
    pk = packing_mod.polydisperse(sp.n_discs, sp.diameters, solid_fraction=sp.solid_fraction,
                                  aspect=sp.aspect, seed=sp.seed)
    return packing_mod.cell_order(pk) if sp.numbering == "cells" else pk


def state_from_packing(scene: Scene, pk: packing_mod.Packing | None = None) -> State:
    """The state of a packing (the scene's own when None): boundary, body forces, pair
    list. `granular.start.initial_state` is what a run starts from (a packing, or the
    recorded state of `specimen.from_run`)."""
    pk = specimen_packing(scene) if pk is None else pk
    x = np.array(pk.x, dtype=float)
    r = np.array(pk.r, dtype=float)
    kin = np.array(pk.boundary, dtype=bool)
    src = scene.path or scene.name
    period = np.zeros(2)
    if scene.boundary.kind in PERIODIC_KINDS:
        if kin.any() or pk.box is None:
            raise InputError(f"{src}: boundary.kind: \"{scene.boundary.kind}\" needs a packing "
                             "with a box and no boundary discs")
        wall = np.array(pk.box, dtype=float)
        period = np.array([wall[1] - wall[0], wall[3] - wall[2]])
        h = 3.0 * (2.0 * float(r.max()) + (scene.solver.skin or default_skin(r)))
        if period.min() < h:
            raise InputError(f"{src}: specimen: a periodic box needs at least {h:.3g} cm "
                             f"(3 (2 r_max + skin)) each way, got {period.min():.3g}")
        state = State(x, np.zeros(len(r)), r, kin, loads(scene, r, kin), wall, False, None,
                      np.zeros(2), 0, np.array([(wall[0] + wall[1]) / 2,
                                                (wall[2] + wall[3]) / 2]),
                      _water(scene, r, kin, np.nan, 0.0), period,
                      cell=scene.boundary.kind == "periodic_cell")
        law = law_table(scene, scene.stages[0].friction)
        state.pairs = rebuild(None, x, r, wall, 0, scene.solver.skin or default_skin(r), law,
                              period)
        return set_out_inplace(scene, state, pk)
    if scene.boundary.kind == "walls":
        if kin.any():
            raise InputError(f"{src}: boundary.kind: the packing has boundary discs but the "
                             "boundary is \"walls\"; set kind = \"discs\"")
        if pk.box is None:
            raise InputError(f"{src}: specimen: the packing has no box line, so the walls "
                             "are not placed (add '# box: xmin xmax ymin ymax')")
        wall = np.array(pk.box, dtype=float)
        if not (wall[1] > wall[0] and wall[3] > wall[2]):
            raise InputError(f"{src}: specimen: walls overlap (box {tuple(wall)}: need "
                             "xmin < xmax and ymin < ymax)")
        has_walls = True
        centre = np.array([(wall[0] + wall[1]) / 2, (wall[2] + wall[3]) / 2])
    else:
        if not kin.any():
            if pk.box is None or scene.specimen.boundary_disc_diameter is None:
                raise InputError(f"{src}: boundary.kind: \"discs\" needs boundary discs in the "
                                 "packing or specimen.boundary_disc_diameter with a box")
            fx = frame_discs(pk.box, scene.specimen.boundary_disc_diameter)
            x = np.vstack([x, fx])
            r = np.concatenate([r, np.full(len(fx), scene.specimen.boundary_disc_diameter / 2)])
            kin = np.concatenate([kin, np.ones(len(fx), bool)])
        if kin.sum() < 3:
            raise InputError(f"{src}: boundary: at least three boundary discs are needed")
        wall = np.zeros(N_WALLS)
        has_walls = False
        centre = x[kin].mean(axis=0)
    skin = scene.solver.skin or default_skin(r)
    law = law_table(scene, scene.stages[0].friction)
    pairs = rebuild(None, x, r, wall, N_WALLS if has_walls else 0, skin, law)
    state = State(x, np.zeros(len(r)), r, kin, loads(scene, r, kin), wall, has_walls,
                  pairs, np.zeros(2), 0, centre, _water(scene, r, kin, np.nan, 0.0))
    return set_out_inplace(scene, state, pk)


def _selected(scene: Scene, n: int, d, r: np.ndarray, kin: np.ndarray) -> np.ndarray:
    """(N,) bool: the discs that [[discs]] table number n (`d`, a DiscSet) selects."""
    src = scene.path or scene.name
    if d.how == "select":
        sel = {"all": np.ones(len(r), bool), "grains": ~kin, "boundary": kin.copy()}[d.which]
    elif d.how == "ids":
        ids = np.asarray(d.which, np.int64)
        if ids.max() >= len(r):
            raise InputError(f"{src}: discs[{n}].ids: disc {int(ids.max())} does not exist (the "
                             f"specimen has {len(r)} discs, numbered from 0)")
        sel = np.zeros(len(r), bool)
        sel[ids] = True
    else:  # the discs of one diameter, to the rounding of a written packing
        sel = np.abs(2.0 * r - d.which) <= 1e-9 * d.which
    if not sel.any():
        raise InputError(f"{src}: discs[{n}].{d.how}: selects no disc")
    if (sel & kin).any():
        given = next(k for k in ("velocity", "omega", "force", "moment", "fixed_rotation")
                     if getattr(d, k) is not None)
        raise InputError(f"{src}: discs[{n}].{given}: selects boundary discs "
                         f"(disc {int(np.flatnonzero(sel & kin)[0])}), which the boundary "
                         "control moves; select grains")
    return sel


def loads(scene: Scene, r: np.ndarray, kin: np.ndarray) -> np.ndarray:
    """(N, 3) the constant loads on the grains in GEM's generalised forces (b_x, b_y,
    m / r) [dyn]: the scene's weight per area on each free disc's area along its
    direction, and the [[discs]] tables' point forces and moments (later tables replace
    earlier ones on the same disc)."""
    body = np.zeros((len(r), 3))
    if scene.body_force is not None:
        bf = scene.body_force
        w = bf.weight_per_area * math.pi * r * r
        body[:, 0] = w * bf.direction[0]
        body[:, 1] = w * bf.direction[1]
        body[kin] = 0.0
    return body + point_loads(scene, r, kin)


def point_loads(scene: Scene, r: np.ndarray, kin: np.ndarray) -> np.ndarray:
    """(N, 3) the [[discs]] tables' point forces and moments as (f_x, f_y, m / r) [dyn]."""
    point = np.zeros((len(r), 3))
    for n, d in enumerate(scene.discs):
        if d.force is None and d.moment is None:
            continue
        sel = _selected(scene, n, d, r, kin)
        if d.force is not None:
            point[sel, 0] = d.force[0]
            point[sel, 1] = d.force[1]
        if d.moment is not None:
            point[sel, 2] = d.moment / r[sel]
    return point


def set_out_inplace(scene: Scene, state: State, pk=None) -> State:
    """A scene's first state as its packing file's vx, vy, omega columns and its [[discs]]
    tables (which replace the file's) set it out: the held rotations, and a dynamic
    solver's initial velocities (cm/s, rad/s; the others at rest). Returns it."""
    state.fixed = held_rotations(scene, state.r, state.kinematic)
    if pk is not None and (pk.v is not None or pk.om is not None):
        moving = (pk.v is not None and np.any(pk.v)) or (pk.om is not None and np.any(pk.om))
        if moving and not solvers.kind_of(scene).dynamic:
            raise InputError(f"{scene.path or scene.name}: specimen.packing: the file gives "
                             f"velocities (vx, vy, omega); {scene.solver.name} is quasi-static "
                             "and has none (solver.name = \"dem\" or \"pymunk\", or --solver "
                             "dem)")
        state.v = np.zeros((state.n, 2))
        state.om = np.zeros(state.n)
        k = len(pk.r)  # a frame of boundary discs made for the packing comes after it
        if pk.v is not None:
            state.v[:k] = pk.v
        if pk.om is not None:
            state.om[:k] = pk.om
        held = state.kinematic & ((state.v != 0.0).any(axis=1) | (state.om != 0.0))
        if held.any():
            raise InputError(f"{scene.path or scene.name}: specimen.packing: boundary disc "
                             f"{int(np.flatnonzero(held)[0])} has a velocity; the boundary "
                             "control moves boundary discs (give them 0)")
    for n, d in enumerate(scene.discs):
        if d.velocity is not None or d.omega is not None:
            sel = _selected(scene, n, d, state.r, state.kinematic)
            if state.v is None:
                state.v = np.zeros((state.n, 2))
                state.om = np.zeros(state.n)
            if d.velocity is not None:
                state.v[sel] = d.velocity
            if d.omega is not None:
                state.om[sel] = d.omega
    if state.om is not None:
        state.om[state.fixed] = 0.0
    return state


def held_rotations(scene: Scene, r: np.ndarray, kin: np.ndarray) -> np.ndarray:
    """(N,) bool: the grains whose rotations the scene holds."""
    fixed = np.zeros(len(r), bool)
    for n, d in enumerate(scene.discs):
        if d.fixed_rotation is not None:
            fixed[_selected(scene, n, d, r, kin)] = d.fixed_rotation
    return fixed


def _water(scene: Scene, r: np.ndarray, kin: np.ndarray, v_ref: float, u: float):
    """State.water of a scene with pore water (None without): Kw, the free discs' solid
    area, the reference void area v_ref [cm^2] (NaN while drained) and u [dyn/cm^2]."""
    if scene.pore_water is None:
        return None
    solid = math.pi * float(np.sum(r[~kin] ** 2))
    return np.array([scene.pore_water.bulk_modulus, solid, v_ref, u])


def drainage_inplace(state: State, undrained: bool) -> None:
    """Pore water between steps: a drained step lets u go to zero; the first undrained step
    after it takes the current void area as the reference where u = 0 (paper: zero pore
    pressure in the initial state)."""
    w = state.water
    if not undrained:
        w[2] = np.nan
        w[3] = 0.0
    elif np.isnan(w[2]):
        W, H = state.box_size()
        w[2] = W * H - w[1]
        w[3] = 0.0


def boundary_increment(state: State, d_eps: np.ndarray, affine: bool = False
                       ) -> tuple[np.ndarray, np.ndarray]:
    """The boundary motion of a strain increment d_eps = (de_x, de_y) (logarithmic,
    compression positive): (dX (N, 3) of the boundary discs by Eq. 16, zero for free
    grains; dwall (4,) wall travel, positive along +x or +y). Every solver applies it:
    GEM at once at the step's start, the DEM as a velocity over its ramp.

    affine = True (GEM's solver.predictor = "affine"): the free grains too move by the
    same map about the boundary's centre, dx = -(1 - exp(-de_x)) (x - x_c), rotations
    kept, so that the increment is not taken by the first layer of contacts alone."""
    de = np.asarray(d_eps, float)
    N = state.n
    dX = np.zeros((N, 3))
    dwall = np.zeros(N_WALLS)
    kin = np.ones(N, bool) if affine else state.kinematic
    strain_move(state.wall_pos, state.x, state.centre, kin, de, dX, dwall)
    if not state.has_walls:
        dwall[:] = 0.0
    return dX, dwall


def cell_gradient(d_eps, d_gamma: float, parts: int = 1) -> np.ndarray:
    """(2, 2) the deformation gradient of a periodic cell's increment: log strains
    d_eps = (de_x, de_y) (compression positive) and the shear strain d_gamma (the change
    of the tilt over the height, x displaced along +x as y grows),
    F = [[exp(-de_x), d_gamma exp(-de_y)], [0, exp(-de_y)]], or with `parts` = n the
    equal part P of it whose n-th power is F (the DEM's ramp): P = [[a, b], [0, c]] with
    a = exp(-de_x / n), c = exp(-de_y / n), b = F_xy (a - c) / (a^n - c^n), or F_xy / (n
    c^(n-1)) when a = c.
    NOTE: the cell is kept upper triangular (a1 along x), the Lees-Edwards form; any
    homogeneous deformation is one of these up to a rigid rotation of the whole
    assembly, which changes no contact force."""
    n = max(int(parts), 1)
    a = math.exp(-float(d_eps[0]) / n)
    c = math.exp(-float(d_eps[1]) / n)
    fxy = float(d_gamma) * math.exp(-float(d_eps[1]))
    if n == 1:
        b = fxy
    elif abs(a - c) > 1e-9 * c:
        b = fxy * (a - c) / (a ** n - c ** n)
    else:  # the limit a -> c (the relative error of the form above would be 1e-16 / |a - c|)
        b = fxy / (n * c ** (n - 1))
    return np.array([[a, b], [0.0, c]])


def apply_cell_gradient_inplace(state: State, F: np.ndarray, law, energy: bool) -> None:
    """Deform the state's periodic cell and every grain with it by F (`cell_gradient`),
    the contacts updated from that motion (granular.contact.kernels.cell_affine_move),
    and count the shear strain: gamma_xy -> (F_xx gamma_xy + F_xy) / F_yy."""
    cell_affine_move(state.x, state.r, contacts_of(state.pairs, law), state.wall_pos,
                     state.period, F, energy)
    state.gamma_xy = cell_shear(state.gamma_xy, F)


def cell_shear(gamma_xy: float, F: np.ndarray, parts: int = 1) -> float:
    """The cell's shear strain after `parts` moves by F: gamma -> (F_xx gamma + F_xy) / F_yy
    each (the tilt over the height, counted through the tilt's remaps)."""
    for _ in range(parts):
        gamma_xy = (F[0, 0] * gamma_xy + F[0, 1]) / F[1, 1]
    return float(gamma_xy)


def add_step_strain_inplace(state: State, size0, d_eps) -> None:
    """Count a finished loading step: the strain from the walls' travel since the box was
    `size0` (stress-controlled modes included), or the applied increment `d_eps` when the
    boundary is not walls; and the step counter."""
    if state.has_walls:
        W, H = state.box_size()
        state.eps += np.log([size0[0] / W, size0[1] / H])
    else:
        state.eps += d_eps
    state.step += 1
