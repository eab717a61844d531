"""The assembly state, and building the initial state from a scene.

`State` holds everything needed to go on from a loading step: positions, rotations, the
pair list with tangential history, the walls, the accumulated strain and counters.
Functions that change a state in place say so with `_inplace` in their name.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from granular import packing as packing_mod
from granular.boundary.kernels import strain_move
from granular.contact.law import law_table
from granular.contact.kernels import reset_forces
from granular.contact.pairs import Pairs, rebuild
from granular.errors import InputError
from granular.scene import Scene

N_WALLS = 4
WALL_NAMES = ("left", "right", "bottom", "top")


@dataclass
class State:
    """Assembly state.

    x: (N, 2) centres [cm]; w: (N,) rotations, counter-clockwise [rad]; r: (N,) radii [cm];
    kinematic: (N,) bool, boundary discs moved by the boundary control (paper Fig. 4);
    body: (N, 2) body force [dyn]; wall_pos: (4,) inside faces of the left, right, bottom and
    top walls [cm] (zeros, unused, when the boundary is discs); has_walls: the four-wall box;
    pairs: candidate contacts with history; eps: (2,) axis strains eps_x, eps_y
    (logarithmic, compression positive) [-]; step: loading steps completed; centre: (2,)
    centre of the boundary at the start, the origin of Eq. 16 and 19 [cm]; water: None for a
    dry scene, else (Kw [dyn/cm^2], A_solid [cm^2], V_ref [cm^2] the void area where u = 0,
    NaN while drained, u [dyn/cm^2] the pore pressure); friction: the law the contact forces
    obey ("test" or "preparation", None before the first step), so that a solver resets
    them only when the law changes; v: (N, 2) velocities [cm/s], om: (N,) angular
    velocities [rad/s] and wall_vel: (4,) wall velocities [cm/s] of the time-stepping
    solvers (None: at rest, and for GEM, which has none).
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
    period: np.ndarray = None  # (Lx, Ly) of a periodic box [cm], zeros when there is none
    friction: str | None = None
    v: np.ndarray | None = None
    om: np.ndarray | None = None
    wall_vel: np.ndarray | None = None

    def __post_init__(self):
        if self.period is None:
            self.period = np.zeros(2)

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


def initial_state(scene: Scene, pk: packing_mod.Packing | None = None) -> State:
    """Build the state a run starts from: packing, boundary, body forces, pair list (or
    the recorded state of `specimen.from_run`)."""
    if pk is None and scene.specimen.from_run is not None:
        return state_from_run(scene, scene.specimen.from_run, scene.specimen.from_step)
    pk = specimen_packing(scene) if pk is None else pk
    x = np.array(pk.x, dtype=float)
    r = np.array(pk.r, dtype=float)
    kin = np.array(pk.boundary, dtype=bool)
    src = scene.path or scene.name
    period = np.zeros(2)
    if scene.boundary.kind == "periodic":
        if kin.any() or pk.box is None:
            raise InputError(f"{src}: boundary.kind: \"periodic\" needs a packing with a box "
                             "and no boundary discs")
        wall = np.array(pk.box, dtype=float)
        period = np.array([wall[1] - wall[0], wall[3] - wall[2]])
        h = 3.0 * (2.0 * float(r.max()) + (scene.solver.skin or default_skin(r)))
        if period.min() < h:
            raise InputError(f"{src}: specimen: a periodic box needs at least {h:.3g} cm "
                             f"(3 (2 r_max + skin)) each way, got {period.min():.3g}")
        state = State(x, np.zeros(len(r)), r, kin, np.zeros_like(x), wall, False, None,
                      np.zeros(2), 0, np.array([(wall[0] + wall[1]) / 2,
                                                (wall[2] + wall[3]) / 2]), None, period)
        law = law_table(scene, scene.stages[0].friction)
        state.pairs = rebuild(None, x, r, wall, 0, scene.solver.skin or default_skin(r), law,
                              period)
        return state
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
    return State(x, np.zeros(len(r)), r, kin, _body_forces(scene, r, kin), wall, has_walls,
                 pairs, np.zeros(2), 0, centre, _water(scene, r, kin, np.nan, 0.0))


def _body_forces(scene: Scene, r: np.ndarray, kin: np.ndarray) -> np.ndarray:
    """(N, 2) body forces [dyn]: the scene's weight per area on each free disc's area."""
    body = np.zeros((len(r), 2))
    if scene.body_force is not None:
        body[:, 1] = -scene.body_force.weight_per_area * math.pi * r * r
        body[kin] = 0.0
    return body


def _water(scene: Scene, r: np.ndarray, kin: np.ndarray, v_ref: float, u: float):
    """State.water of a scene with pore water (None without): Kw, the free discs' solid
    area, the reference void area v_ref [cm^2] (NaN while drained) and u [dyn/cm^2]."""
    if scene.pore_water is None:
        return None
    solid = math.pi * float(np.sum(r[~kin] ** 2))
    return np.array([scene.pore_water.bulk_modulus, solid, v_ref, u])


def _match_ft_inplace(pairs: Pairs, N: int, i, j, ft) -> None:
    """Give each pair of `pairs` the recorded tangential force of the same (i, j), if any."""
    keys = np.asarray(i, np.int64) * (N + 4) + np.asarray(j, np.int64)
    ft = np.asarray(ft, float)
    if not len(keys):
        return
    order = np.argsort(keys, kind="stable")
    keys, ft = keys[order], ft[order]
    mine = pairs.keys(N)
    pos = np.searchsorted(keys, mine)
    hit = (pos < len(keys)) & (keys[np.minimum(pos, len(keys) - 1)] == mine)
    pairs.ft[:pairs.n][hit] = ft[pos[hit]]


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


def state_from_run(scene: Scene, path, k: int = -1) -> State:
    """The state of recorded step `k` of a run file, for a new run of `scene` by any solver.

    Positions, rotations, wall positions, strains and every recorded contact's tangential
    force (matched by (i, j)) are taken as recorded; the pore water, if the scene has it,
    starts drained (u = 0), and the step counter at 0. Velocities are not recorded: a
    dynamic solver starts from rest. Raises InputError when the file cannot be used.
    """
    from granular.runfile import open_run, require_record
    src = scene.path or scene.name
    try:
        rf = open_run(path)
    except InputError as e:
        raise InputError(f"{src}: specimen.from_run: {e}") from None
    with rf:
        require_record(rf)
        if rf.n_steps == 0:
            raise InputError(f"{src}: specimen.from_run: {path} has no complete step")
        data = rf.step(k)
        r = np.asarray(rf.static["r"], float)
        kin = np.asarray(rf.static["boundary"], bool)
        g, walls, contacts = data["grains"], data["walls"], data["contacts"]
        if not contacts or "ft" not in contacts:
            raise InputError(f"{src}: specimen.from_run: {path} was written without contacts "
                             "([output] contacts = false); its tangential forces are lost")
        box = tuple(float(v) for v in walls["position"]) if "position" in walls else None
        if (box is None) != (scene.boundary.kind != "walls"):
            raise InputError(f"{src}: specimen.from_run: {path} has "
                             f"{'no walls' if box is None else 'walls'}, the scene's boundary "
                             f"is \"{scene.boundary.kind}\"")
        pk = packing_mod.Packing(np.asarray(g["x"], float), r, kin, box)
        sc = data["scalars"]
        st = initial_state(_without_from_run(scene), pk)
        if "w" in g:
            st.w[:] = g["w"]
        st.eps[:] = (float(sc["eps_x"]), float(sc["eps_y"]))
        _match_ft_inplace(st.pairs, st.n, contacts["i"], contacts["j"], contacts["ft"])
    return st


def restore_state(scene: Scene, static: dict, data: dict, friction: str) -> State:
    """The state a run goes on from after a recorded step, exactly: what `--resume` starts
    from, and what every run starts its next step from (gemlab.api.run), so that a resumed
    run is the uninterrupted one bit for bit.

    static: the run file's static data (r, boundary, centre, box, period); data: one
    complete step as `RunFile.step` or `RunWriter.read_step` returns it, written by
    `granular.record.measure`; friction: the law of that step ("test" or "preparation").

    NOTE: the pair list is rebuilt from the recorded positions and the recorded tangential
    forces are matched to it by (i, j); geometry and normal forces are computed again from
    the positions (they are functions of them), and the law's limits are applied to the
    tangential forces. A recorded state therefore goes on as the in-memory one would, up to
    rounding, and the run and its resumption go on identically.
    """
    g, walls, sc, contacts = data["grains"], data["walls"], data["scalars"], data["contacts"]
    r = np.asarray(static["r"], float)
    kin = np.asarray(static["boundary"], bool)
    N = len(r)
    x = np.array(g["x"], dtype=float)
    w = np.array(g["w"], dtype=float) if "w" in g else np.zeros(N)
    box = np.array(static["box"], dtype=float)
    period = np.array(static["period"], dtype=float)
    has_walls = scene.boundary.kind == "walls"
    wall_pos = np.array(walls["position"], dtype=float) if has_walls else box.copy()
    water = None if scene.pore_water is None else \
        _water(scene, r, kin, float(sc["v_ref"]), float(sc["u"]))
    law = law_table(scene, friction)
    skin = scene.solver.skin or default_skin(r)
    pairs = rebuild(None, x, r, wall_pos, N_WALLS if has_walls else 0, skin, law,
                    period if period[0] > 0 else None)
    if contacts and "ft" in contacts:
        _match_ft_inplace(pairs, N, contacts["i"], contacts["j"], contacts["ft"])
        reset_forces(pairs.delta, pairs.j, pairs.n, N, law, pairs.fn, pairs.ft)
    state = State(x, w, r, kin, _body_forces(scene, r, kin), wall_pos, has_walls, pairs,
                  np.array([float(sc["eps_x"]), float(sc["eps_y"])]), int(sc["loading_step"]),
                  np.array(static["centre"], dtype=float), water, period, friction)
    if "v" in g:
        state.v = np.array(g["v"], dtype=float)
        state.om = np.array(g["om"], dtype=float)
        state.wall_vel = (np.array(walls["velocity"], dtype=float) if "velocity" in walls
                          else np.zeros(N_WALLS))
    return state


def _without_from_run(scene: Scene) -> Scene:
    from dataclasses import replace
    return replace(scene, specimen=replace(scene.specimen, from_run=None))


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
