"""The states a run starts from: a scene's initial state (its packing, or another run's
recorded step), and the exact state a run goes on from after a recorded step.

`initial_state` is the one call for a scene's first state; `state_from_run` reads another
run's step for a new run of any solver (specimen.from_run); `restore_state` is what
`--resume` and every next step of a run start from, so that a resumed run is the
uninterrupted one bit for bit. The state itself and the state of a packing are
`granular.state`.
"""
from __future__ import annotations

import numpy as np

from granular import packing as packing_mod
from granular.contact.kernels import reset_forces
from granular.contact.law import law_table
from granular.contact.pairs import Pairs, rebuild
from granular.errors import InputError
from granular.record import recorded_cell
from granular.runfile import open_run, require_record
from granular.scene import Scene
from granular.state import (N_WALLS, State, _water, default_skin, held_rotations, loads,
                            state_from_packing)


def initial_state(scene: Scene, pk: packing_mod.Packing | None = None) -> State:
    """Build the state a run starts from: packing, boundary, body forces, pair list (or
    the recorded state of `specimen.from_run`)."""
    if pk is None and scene.specimen.from_run is not None:
        return state_from_run(scene, scene.specimen.from_run, scene.specimen.from_step)
    return state_from_packing(scene, pk)


def state_from_run(scene: Scene, path, k: int = -1) -> State:
    """The state of recorded step `k` of a run file, for a new run of `scene` by any solver.

    Positions, rotations, wall positions, strains and every recorded contact's tangential
    force (matched by (i, j)) are taken as recorded; the pore water, if the scene has it,
    starts drained (u = 0), and the step counter at 0. Velocities are not recorded: a
    dynamic solver starts from rest. Raises InputError when the file cannot be used.
    """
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
        sc = data["scalars"]
        cell = scene.boundary.kind == "periodic_cell"
        period = recorded_cell(sc)
        if scene.boundary.kind == "periodic" or cell != (period is not None):
            raise InputError(f"{src}: specimen.from_run: a periodic box starts from its "
                             "packing only, and a periodic cell from a run in a periodic cell"
                             f" ({path} {'is' if period is not None else 'is not'} one)")
        if cell:  # the cell as the step left it, about the run's fixed corner
            o = np.asarray(rf.static["box"], float)
            box = (o[0], o[0] + period[0], o[2], o[2] + period[1])
        else:
            box = tuple(float(v) for v in walls["position"]) if "position" in walls else None
        if not cell and (box is None) != (scene.boundary.kind != "walls"):
            raise InputError(f"{src}: specimen.from_run: {path} has "
                             f"{'no walls' if box is None else 'walls'}, the scene's boundary "
                             f"is \"{scene.boundary.kind}\"")
        pk = packing_mod.Packing(np.asarray(g["x"], float), r, kin, box)
        st = state_from_packing(_without_from_run(scene), pk)
        if cell:  # its tilt and shear, and the pairs under that tilt
            st.period[2] = period[2]
            st.gamma_xy = float(sc["gamma_xy"])
            st.pairs = rebuild(None, st.x, st.r, st.wall_pos, 0,
                               scene.solver.skin or default_skin(st.r),
                               law_table(scene, scene.stages[0].friction), st.period)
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
    cell = scene.boundary.kind == "periodic_cell"
    if cell:  # the cell as the step left it, about its fixed lower-left corner
        period = recorded_cell(sc)
        wall_pos[1] = wall_pos[0] + period[0]
        wall_pos[3] = wall_pos[2] + period[1]
    water = None if scene.pore_water is None else \
        _water(scene, r, kin, float(sc["v_ref"]), float(sc["u"]))
    law = law_table(scene, friction)
    skin = scene.solver.skin or default_skin(r)
    pairs = rebuild(None, x, r, wall_pos, N_WALLS if has_walls else 0, skin, law,
                    period if period[0] > 0 else None)
    if contacts and "ft" in contacts:
        _match_ft_inplace(pairs, N, contacts["i"], contacts["j"], contacts["ft"])
        reset_forces(pairs.delta, pairs.j, pairs.n, N, law, pairs.fn, pairs.ft)
    state = State(x, w, r, kin, loads(scene, r, kin), wall_pos, has_walls, pairs,
                  np.array([float(sc["eps_x"]), float(sc["eps_y"])]), int(sc["loading_step"]),
                  np.array(static["centre"], dtype=float), water, period, friction,
                  cell=cell, gamma_xy=float(sc["gamma_xy"]) if cell else 0.0,
                  fixed=held_rotations(scene, r, kin))
    if "v" in g:
        state.v = np.array(g["v"], dtype=float)
        state.om = np.array(g["om"], dtype=float)
        state.wall_vel = (np.array(walls["velocity"], dtype=float) if "velocity" in walls
                          else np.zeros(N_WALLS))
    return state


def _without_from_run(scene: Scene) -> Scene:
    from dataclasses import replace
    return replace(scene, specimen=replace(scene.specimen, from_run=None))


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
