"""The explicit DEM reference: orchestration of `dem_reference.kernels`.

`DEMSolver(scene, state)` runs the scene's loading steps as GEM does, from the same state,
with the same contact law, pair list, boundary increments and wall kernels: only the way a
step reaches equilibrium differs (time integration with damping instead of the release).
A loading step ends when the grains are quasi-static (unbalanced-force ratio, kinetic
energy and stress error within the scene's `[dem]` tolerances).

    >>> from dem_reference.solver import DEMSolver                 # doctest: +SKIP
    >>> solver = DEMSolver(scene, state)
    >>> stats = solver.solve_step_inplace(state, step)
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from dem_reference import kernels as K
from dem_reference.settings import DEMSettings
from granular.boundary import DRY, step_boundary
from granular.boundary.kernels import HOLD
from granular import record
from granular.arrays import Boundary, contacts_of, grains_of
from granular.contact.kernels import reset_forces
from granular.contact.pairs import rebuild
from granular.errors import ConvergenceError, InputError, SolverError
from granular.protocols import LoadStep, programme
from granular.scene import Scene
from granular.solvers import DYNAMIC_COLUMNS
from granular.contact.law import law_table
from granular.boundary.cell import CellControl
from granular.state import (N_WALLS, State, add_step_strain_inplace, cell_gradient, cell_shear,
                            default_skin, drainage_inplace)

BLOCK = 20_000  # time steps per numba call between progress reports


@dataclass(frozen=True)
class DEMStepStats(record.StepStats):
    """What the DEM reports about one loading step: the shared fields (iterations = time
    steps) and the DEM's own, its COLUMNS."""
    COLUMNS: ClassVar[dict] = {
        **DYNAMIC_COLUMNS,
        "mass_scale": ("-", "factor on every mass (1: none)", np.float64),
        "unbalanced_ratio": ("-", "mean abs(resultant) of free grains with contacts / mean normal contact force, at the end", np.float64),
        "kinetic_ratio": ("-", "kinetic energy / elastic energy of the contacts, at the end", np.float64),
        "e_damping": ("dyn/cm", "energy taken by the damping (local or dashpots) in the step / A", np.float64),
    }
    dt: float = 0.0
    time: float = 0.0
    mass_scale: float = 1.0
    unbalanced_ratio: float = 0.0
    kinetic_energy: float = 0.0
    kinetic_ratio: float = 0.0
    e_damping: float = 0.0
    servo_capped: int = 0

    @classmethod
    def columns(cls, scene: Scene) -> dict:
        """Without [output] energy the damping energy is not one of them."""
        if scene.output.energy:
            return cls.COLUMNS
        return {k: v for k, v in cls.COLUMNS.items() if k != "e_damping"}


def _stress_controlled(scene: Scene) -> bool:
    """Whether any loading step of the scene has a stress-controlled mode."""
    return any(st.stress_controlled for st in programme(scene))


def masses(scene: Scene, r: np.ndarray, scale: float | None = None,
           who: str = "the DEM") -> np.ndarray:
    """Disc masses per unit depth [g]: density * pi r^2, times `scale` (None: the scene's
    dem.mass_scale); the one home of the masses of the DEM and of pymunk (scale 1)."""
    rho = scene.materials.density
    if rho is None:
        raise InputError(f"{scene.path or scene.name}: materials.density: required by "
                         f"{who} (grain density [g/cm^3]; the paper's grains: 2.53)")
    if scale is None:
        scale = (scene.settings_of("dem") or DEMSettings()).mass_scale
    return rho * math.pi * r ** 2 * scale


def critical_dt(scene: Scene, m: np.ndarray) -> float:
    """2 sqrt(m_min / k_max) [s]: the central-difference limit of the lightest disc (masses
    m, from `masses`) on the stiffest contact spring (kn or kt, disc-disc or disc-wall)."""
    mat = scene.materials
    kmax = max(mat.disc_disc.kn, mat.disc_wall.kn, mat.disc_disc.kt, mat.disc_wall.kt)
    return 2.0 * math.sqrt(float(m.min()) / kmax)


class DEMSolver:
    """Damped explicit DEM (Cundall-Strack) on the shared scene, state and protocols.

    Parameters
    ----------
    scene : the validated scene with its `[dem]` settings and materials.density
    state : the state it starts from (for the masses and the critical time step); its
        velocities are its own (a scene's [[discs]] velocities, a DEM run's record), else zero
        (a static state, as GEM leaves it)
    """

    name = "dem-leapfrog"

    def __init__(self, scene: Scene, state: State):
        if scene.settings_of("dem") is None:
            scene = scene.with_settings("dem", DEMSettings())
        self.scene = scene
        self._ramp_F = np.zeros((2, 2))  # a periodic cell's move of a ramp's time step
        d = scene.settings_of("dem")
        src = scene.path or scene.name
        if state.cell and _stress_controlled(scene):
            touching = int(np.sum(state.pairs.delta[:state.pairs.n] > 0.0))
            if touching < state.n:
                # NOTE: a grain that flies free of contacts is not slowed by local damping
                # (its force is zero), so the cell's corrections, made between quasi-static
                # states, never start: measured, 2e6 time steps without one on 100 discs
                raise InputError(
                    f"{src}: the DEM cannot consolidate a loose packing in a periodic cell "
                    f"({touching} touching contacts for {state.n} grains; its local damping "
                    "leaves a grain flying free of contacts undamped): consolidate it with "
                    "GEM and start the DEM from that run (specimen.from_run, from_step)")
        self.m = masses(scene, state.r)
        self.dt_crit = critical_dt(scene, self.m)
        if d.dt is not None and d.dt > self.dt_crit:
            raise InputError(f"{src}: dem.dt: {d.dt:g} s is above the critical time step "
                             f"{self.dt_crit:.4g} s (2 sqrt(m_min / k_max))")
        self.dt = d.dt if d.dt is not None else d.safety * self.dt_crit
        self.local = d.local_damping if d.damping == "local" else 0.0
        self.visc = d.viscous_ratio if d.damping == "viscous" else 0.0
        N = state.n
        self._at_rest_inplace(state)
        self.F = np.zeros((N, 3))
        self.Fd = np.zeros((N, 3))
        self.wall_fd = np.zeros(N_WALLS)
        self.nc = np.zeros(N, np.int64)
        self.dX = np.zeros((N, 3))
        self.wall_force = np.zeros(N_WALLS)
        self.wall_k = np.zeros(N_WALLS)
        self.dwall = np.zeros(N_WALLS)
        self.sigma = np.zeros(2)
        self.err = np.zeros(2)
        self.info = np.zeros(10)
        self.wparams = np.array([d.servo_gain, d.servo_step_max, scene.materials.disc_wall.kn])

    @staticmethod
    def _at_rest_inplace(state: State) -> None:
        """Give a state without velocities (from GEM, a packing, --from) zero ones."""
        if state.v is None:
            state.v = np.zeros((state.n, 2))
            state.om = np.zeros(state.n)
        if state.wall_vel is None:
            state.wall_vel = np.zeros(N_WALLS)

    def _prepare(self, state: State, friction: str):
        """The law of a run of time steps (forces made to obey it when it changes) and a
        pair list valid for half a skin of travel from here; returns (law, skin)."""
        scene = self.scene
        law = law_table(scene, friction)
        skin = scene.solver.skin or default_skin(state.r)
        p = state.pairs
        if state.friction != friction:
            reset_forces(p.delta, p.j, p.n, state.n, law, p.fn, p.ft)
            state.friction = friction
        self._at_rest_inplace(state)
        state.pairs = rebuild(p, state.x, state.r, state.wall_pos,
                              N_WALLS if state.has_walls else 0, skin, law, state.period)
        return law, skin

    def _steps(self, state, law, skin, refs, boundary, water, Minv, stress_mode, target,
               ramp_de, ramp_left, steps, check_every, tols, dt=None):
        """Up to `steps` time steps (kernels.run_steps) of `dt` (None: the solver's); on
        NEEDS_REBUILD the pair list is rebuilt here and `refs` (x_ref, wall_ref) reset.
        Returns the kernel's status."""
        p = state.pairs
        energy = self.scene.output.energy
        tangential = bool(K.has_tangential(law, p.ft, p.n, energy))
        status = K.run_steps(
            grains_of(state), contacts_of(p, law),
            Boundary(boundary, state.wall_pos, Minv, stress_mode, target, self.wparams, water,
                     state.period),
            K.Motion(self.m, state.v, state.om, state.wall_vel,
                     self.dt if dt is None else dt, self.local,
                     self.visc),
            K.Ramp(ramp_de, state.centre, ramp_left, self._ramp_F),
            K.Stop(steps, check_every, tols[0], tols[1], tols[2], refs[0], refs[1],
                   0.5 * skin),
            K.Work(self.F, self.Fd, self.wall_fd, self.wall_force, self.wall_k, self.nc,
                   self.dX, self.dwall, self.sigma, self.err, self.info),
            energy, tangential)
        if status == K.NEEDS_REBUILD:
            state.pairs = rebuild(p, state.x, state.r, state.wall_pos,
                                  N_WALLS if state.has_walls else 0, skin, law, state.period)
            refs[0][:] = state.x
            refs[1][:] = state.wall_pos
        return status

    def advance_inplace(self, state: State, n_steps: int, friction: str = "test") -> np.ndarray:
        """Exactly `n_steps` time steps with the boundary held (no servo, no ramp, no
        convergence test): free dynamics from the current velocities, for tests and
        studies. Returns a copy of the kernel's info array (see kernels.run_steps); its
        damping energy info[K.DAMPING] is that of these steps [erg]."""
        law, skin = self._prepare(state, friction)
        self._held_inplace(state, law, skin, n_steps, n_steps, n_steps + 1, self.dt, "")
        return self.info.copy()

    def _held_inplace(self, state, law, skin, n, block, check_every, dt, where,
                      progress=None) -> int:
        """n time steps of dt with the boundary held and no stopping test, `block` a call
        and the unbalance checked every `check_every`; self.info holds the kernel's info of
        them all. Returns the pair-list builds; SolverError (prefixed `where`) on blow-up."""
        refs = (state.x.copy(), state.wall_pos.copy())
        self.info[:] = 0.0
        done, rebuilds = 0, 1
        while done < n:
            status = self._steps(state, law, skin, refs, HOLD, DRY, np.eye(2),
                                 np.zeros(2, np.bool_), np.zeros(2), np.zeros(2), 0,
                                 min(block, n - done), check_every, (-1.0, -1.0, 0.0), dt)
            done += int(self.info[K.STEPS])
            rebuilds += status == K.NEEDS_REBUILD
            if progress is not None:
                progress(done, float(self.info[K.RESIDUAL]), 0.0)
            if status in (K.NOT_FINITE, K.TOO_FAST):
                raise SolverError(f"{where}the DEM blew up at time step {done} (grain "
                                  f"{int(self.info[K.WORST])}, dt = {dt:.3g} s); lower "
                                  "dem.safety")
        return rebuilds

    def _motion_inplace(self, state, step, law, skin, t0, progress) -> DEMStepStats:
        """A step of free motion (a `motion` stage): the step's duration in n =
        ceil(duration / dt) equal time steps (at most dt each, so that the step lasts its
        duration exactly), the boundary held and no stopping test; the checks every
        check_every time steps give the record's unbalance (at the last check) and the
        progress."""
        d = self.scene.settings_of("dem")
        n = max(1, math.ceil(step.duration / self.dt * (1.0 - 1e-12)))
        dt = step.duration / n
        A0 = state.area()
        rebuilds = self._held_inplace(state, law, skin, n, BLOCK, min(d.check_every, n), dt,
                                      f"loading step {state.step + 1}: ", progress)
        info = self.info
        kin = float(info[K.KINETIC])
        # NOTE: the unbalanced ratio of a motion step is 0 when no grain touches (free
        # flight: no contact force to measure it by), not the kernel's infinity
        ratio = float(info[K.RATIO]) if np.isfinite(info[K.RATIO]) else 0.0
        return DEMStepStats(n, float(info[K.RESIDUAL]), int(info[K.WORST]), 0.0, rebuilds,
                            time.perf_counter() - t0, dt, n * dt, d.mass_scale, ratio, kin,
                            kin / max(float(info[K.ELASTIC]), 1e-300),
                            float(info[K.DAMPING]) / A0, int(info[K.CAPPED]))

    def solve_step_inplace(self, state: State, step: LoadStep, progress=None) -> DEMStepStats:
        """Bring `state` to a quasi-static state under `step`, in place.

        Raises ConvergenceError at dem.max_steps (naming the unbalanced ratio, kinetic
        energy and worst grain) and SolverError when the integration blows up (a grain
        moving more than a tenth of its radius in one time step, or a value that is not
        finite), naming the time step and the grain; the state is left as it was then.
        """
        t0 = time.perf_counter()
        scene, d = self.scene, self.scene.settings_of("dem")
        law, skin = self._prepare(state, step.friction)
        p = state.pairs
        p.reset_accumulators_inplace()
        if state.water is not None:
            drainage_inplace(state, step.undrained)
        if step.duration > 0.0:
            return self._motion_inplace(state, step, law, skin, t0, progress)
        size0 = state.box_size() if state.has_walls else None
        de = step.d_eps
        moves = de.any() or (state.cell and step.d_gamma_xy != 0.0)
        ramp = d.ramp_steps if moves else 0
        # NOTE: the increment as ramp equal log-strain parts from the current box, so that
        # the servo's moves in between do not change the strain it applies (GEM applies
        # the same increment at once); a periodic cell and every grain with it deform by
        # ramp equal parts of the deformation gradient (granular.state.cell_gradient), the
        # grains' velocities kept as their departure from that affine motion
        ramp_de = de / max(ramp, 1)
        self._ramp_F = (cell_gradient(de, step.d_gamma_xy, ramp) if state.cell and moves
                        else np.zeros((2, 2)))
        ramps = [(self._ramp_F, ramp)] if state.cell and moves else []
        # a periodic cell's stress-controlled modes: met between quasi-static states, each
        # correction ramped as a strain increment (granular.boundary.cell)
        cell = CellControl.of(state, step, law)
        boundary, water = step_boundary(state, step)
        Minv = np.linalg.inv(step.M)
        rebuilds = 1
        refs = (state.x.copy(), state.wall_pos.copy())
        info = self.info
        info[:] = 0.0
        info[K.RAMP_LEFT] = ramp
        total = 0
        A0 = state.area()
        while True:
            block = min(BLOCK, d.max_steps - total)
            status = self._steps(state, law, skin, refs, boundary, water, Minv,
                                 step.stress_mode, step.target, ramp_de,
                                 int(info[K.RAMP_LEFT]), block, d.check_every, (d.unbalanced_tol, d.kinetic_tol,
                                                 scene.solver.stress_tol))
            total += int(info[K.STEPS])
            if progress is not None:
                progress(total, float(info[K.RESIDUAL]), float(info[K.SERR]))
            if status == K.CONVERGED:
                if cell is not None:
                    err, cell_err = cell.error(state)
                    if cell_err > scene.solver.stress_tol:
                        if total >= d.max_steps or cell.exhausted:
                            raise ConvergenceError(
                                f"loading step {state.step + 1} (stage {step.stage + 1} "
                                f"\"{step.kind}\", step {step.index + 1}): the periodic cell "
                                f"missed its stress target by {cell_err:.4g} dyn/cm "
                                f"(stress_tol {scene.solver.stress_tol:g}) after {total} time "
                                f"steps and {cell.corrections} corrections")
                        n_ramp = max(d.ramp_steps, 1)
                        self._ramp_F = cell_gradient(*cell.correction(state, err), n_ramp)
                        ramps.append((self._ramp_F, n_ramp))
                        info[K.RAMP_LEFT] = n_ramp
                        continue
                break
            if status in (K.NOT_FINITE, K.TOO_FAST):
                what = ("a value stopped being finite" if status == K.NOT_FINITE else
                        "a grain moved more than a tenth of its radius in one time step")
                grain = (f"grain {int(info[K.WORST])}" if info[K.WORST] >= 0 else
                         "every grain finite: the boundary's stress or the contacts' energy")
                raise SolverError(
                    f"loading step {state.step + 1}: the DEM blew up at time step {total}: "
                    f"{what} ({grain}, dt = {self.dt:.3g} s, kinetic energy "
                    f"{info[K.KINETIC]:.3g} erg); lower dem.safety or dem.servo_gain")
            if status == K.NEEDS_REBUILD:
                rebuilds += 1
                continue
            if total >= d.max_steps:
                p = state.pairs
                touching = int(np.sum(p.delta[:p.n] > 0.0))
                # NOTE: a specimen that has liquefied fully carries no stress: named, since
                # the unbalanced ratio of no contact (0) says nothing of it
                why = ("no grain touches another (a packing that has liquefied fully, or "
                       "is loose, carries no stress): " if touching == 0 else "")
                raise ConvergenceError(
                    f"loading step {state.step + 1} (stage {step.stage + 1} \"{step.kind}\", "
                    f"step {step.index + 1}): not quasi-static after {total} time steps: {why}"
                    f"unbalanced ratio {info[K.RATIO]:.3g} (tol {d.unbalanced_tol:g}), "
                    f"kinetic / elastic energy {info[K.KINETIC] / max(info[K.ELASTIC], 1e-300):.3g} (tol "
                    f"{d.kinetic_tol:g}), stress error {info[K.SERR]:.4g} dyn/cm, max |F| "
                    f"{info[K.RESIDUAL]:.4g} dyn at grain {int(info[K.WORST])}")
        for F, n in ramps:
            state.gamma_xy = cell_shear(state.gamma_xy, F, n)
        add_step_strain_inplace(state, size0, de)
        serr = float(info[K.SERR])
        if cell is not None:
            state.eps += cell.applied[:2]
            serr = cell_err
        kin = float(info[K.KINETIC])
        return DEMStepStats(total, float(info[K.RESIDUAL]), int(info[K.WORST]),
                            serr, rebuilds, time.perf_counter() - t0, self.dt,
                            total * self.dt, d.mass_scale, float(info[K.RATIO]), kin,
                            kin / max(float(info[K.ELASTIC]), 1e-300),
                            float(info[K.DAMPING]) / A0, int(info[K.CAPPED]))
