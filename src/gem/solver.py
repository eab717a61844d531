"""GEM orchestration: one loading step at a time, in plain Python around the kernels.

Per loading step (paper Fig. 1, as NOTES.md reads it): apply the step's boundary increment
(strain-controlled walls and boundary discs move, stress-controlled modes get their new
targets), then iterate the Jacobi release in numba blocks until every free grain has
F^t F <= a^2 and every stress-controlled mode is within `stress_tol`. Between blocks the
orchestrator rebuilds the pair list when elements have moved by half the skin, and reports
progress. Nothing is computed for parts the scene does not declare.

With solver.method = "twolevel" the same loop runs in short blocks, with a global
correction from the assembled stiffness before each (gem.twolevel), kept only when it
helps; the problem and the stopping test are the same.
"""
from __future__ import annotations

import copy
import time
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from gem import kernels as K
from gem.twolevel import TwoLevel
from granular.contact.kernels import reset_forces
from granular import record
from granular.arrays import boundary_of, contacts_of, grains_of
from granular.contact.pairs import rebuild
from granular.errors import ConvergenceError, SolverError
# a contact overlapping by more than OVERLAP_MAX of its smaller radius: the release has
# diverged (SolverError); the bound every run checks after each step (granular.guards)
from granular.guards import OVERLAP_MAX, largest_overlap
from granular.protocols import LoadStep
from granular.scene import Scene
from granular.boundary import step_boundary
from granular.boundary.cell import CellControl
from granular.contact.law import law_table
from granular.state import (N_WALLS, State, add_step_strain_inplace,
                            apply_cell_gradient_inplace, boundary_increment, cell_gradient,
                            default_skin, drainage_inplace)

BLOCK = 4096  # iterations per numba call between progress reports
CYCLE_ALPHA = 0.9  # factor on alpha when the release is caught in a two-cycle
RETRY_ALPHA = 2.0 / 3.0  # factor on alpha when a step is started again after a divergence


class Diverged(SolverError):
    """The release diverged in a loading step (a force or position not finite, or an
    overlap above OVERLAP_MAX of the smaller radius)."""


@dataclass(frozen=True)
class StepStats(record.StepStats):
    """What GEM reports about one loading step: the shared fields (granular.record.StepStats)
    and its own, COLUMNS (those of FIRE and of the landing only where the scene runs them).
    cases: (4,) releases by case a, b, c, d summed over the iterations; alpha: the release
    factor the step ended with; cycles: limit cycles detected and broken; tried: global
    corrections made (kept or taken back).
    """
    RELEASE_COLUMNS: ClassVar[dict] = {
        "case_a": ("-", "releases by case a (S regular), summed over iterations", np.int64),
        "case_b": ("-", "releases by case b (no contact)", np.int64),
        "case_c": ("-", "releases by case c (one contact)", np.int64),
        "case_d": ("-", "releases by case d (S singular, two or more contacts)", np.int64),
        "alpha": ("-", "release factor alpha at the end of the step (lowered after limit cycles)", np.float64),
        "cycles": ("-", "limit cycles of the release detected and broken in the step", np.int64),
        "retries": ("-", "times the step was started again with alpha lowered by a third after its release diverged", np.int64),
        "corrections": ("-", "global corrections kept by the accelerated release (solver.method = \"twolevel\"; 0 with \"jacobi\")", np.int64),
        "corrections_tried": ("-", "global corrections made, kept or taken back", np.int64),
        "factorisations": ("-", "sparse LU factorisations of the global stiffness model", np.int64),
    }
    # FIRE's (solver.method = "fire") and the landing free flight's (solver.landing = true)
    FIRE_COLUMNS: ClassVar[dict] = {
        "fire_restarts": ("-", "FIRE restarts (power P <= 0: v zeroed, dt shrunk) in the step", np.int64),
        "fire_dt": ("-", "FIRE's dt averaged over the step's iterations, in release moves", np.float64),
        "fire_capped": ("-", "FIRE moves of a grain shortened to half the neighbour skin, summed over iterations", np.int64),
    }
    LANDING_COLUMNS: ClassVar[dict] = {
        "landed": ("-", "moves of grains without contact shortened to their first touch (landings), summed over iterations", np.int64),
    }
    COLUMNS: ClassVar[dict] = {**RELEASE_COLUMNS, **FIRE_COLUMNS, **LANDING_COLUMNS}
    cases: np.ndarray = None
    alpha: float = 0.0
    cycles: int = 0
    retries: int = 0
    corrections: int = 0
    tried: int = 0
    factorisations: int = 0
    fire_restarts: int = 0
    fire_dt: float = 0.0
    fire_capped: int = 0
    landed: int = 0

    @classmethod
    def columns(cls, scene: Scene) -> dict:
        """FIRE's columns with solver.method = "fire", the landing's with solver.landing."""
        s = scene.solver
        return {k: v for k, v in cls.COLUMNS.items()
                if (s.method == "fire" or k not in cls.FIRE_COLUMNS)
                and (s.landing or k not in cls.LANDING_COLUMNS)}

    @property
    def case_a(self) -> int:
        return int(self.cases[0])

    @property
    def case_b(self) -> int:
        return int(self.cases[1])

    @property
    def case_c(self) -> int:
        return int(self.cases[2])

    @property
    def case_d(self) -> int:
        return int(self.cases[3])

    @property
    def corrections_tried(self) -> int:
        return self.tried


class GEMSolver:
    """The granular element method with the simultaneous (Jacobi) release, or that release
    accelerated by global corrections (solver.method = "twolevel", gem.twolevel).

    Parameters
    ----------
    scene : the validated scene; its `solver` table gives alpha, alpha', beta, beta',
        a [dyn], stress_tol [dyn/cm], the iteration cap and the wall control settings.
    """

    def __init__(self, scene: Scene, state: State | None = None):
        # state: unused (GEM has no masses; granular.solvers.Solver builds every solver so)
        self.scene = scene
        self.name = f"gem-{scene.solver.method}"
        s = scene.solver
        self.params = np.array([s.alpha, s.alpha1, s.beta, s.beta1, s.rcond_tol,
                                scene.materials.disc_disc.kn])
        self.wparams = np.array([s.wall_alpha, s.wall_step_max, scene.materials.disc_wall.kn])
        self.a2 = s.accuracy ** 2
        self._landing = None  # the landing's buffers while a step with solver.landing runs
        self.fire = K.FireParams(s.fire_dt_start, s.fire_dt_max, s.fire_dt_min, s.fire_f_inc,
                                 s.fire_f_dec, s.fire_a_start, s.fire_f_a, s.fire_n_delay,
                                 s.landing)

    def _buffers(self, N):
        if getattr(self, "_N", None) != N:
            self._N = N
            self.F = np.zeros((N, 3))
            self.S = np.zeros((N, 6))
            self.nc = np.zeros(N, np.int64)
            self.last_c = np.zeros(N, np.int64)
            self.dX = np.zeros((N, 3))
            self.dX_prev = np.zeros((N, 3))
            self.wall_force = np.zeros(N_WALLS)
            self.wall_k = np.zeros(N_WALLS)
            self.dwall = np.zeros(N_WALLS)
            self.sigma = np.zeros(2)
            self.err = np.zeros(2)
            self.info = np.zeros(4)
            self.scale = np.ones(N)
            self.v = np.zeros((N, 3))
            self.vwall = np.zeros(N_WALLS)

    def solve_step_inplace(self, state: State, step: LoadStep, progress=None) -> StepStats:
        """Bring `state` to equilibrium under loading step `step`, in place.

        Raises ConvergenceError naming the step, the residual and the worst grain when the
        iteration cap is reached, and SolverError when a value stops being finite or the
        release diverges; the state is then left as it was at the failure, and the caller
        keeps earlier steps.

        NOTE: departure from the paper, which keeps alpha constant. A step whose release
        diverges (Diverged) is started again from the state it began with, alpha lowered
        by RETRY_ALPHA, up to solver.divergence_retries times; the record's columns
        retries and alpha say so. A step that does not diverge runs exactly as without
        this guard (the suite's kt / kn = 0 case diverges at the paper's alpha = 0.75 and
        converges at 0.5: docs/comparison.md).
        """
        t0 = time.perf_counter()
        alpha = self.scene.solver.alpha
        retries = 0
        while True:
            keep = (copy.deepcopy(state) if retries < self.scene.solver.divergence_retries
                    else None)
            try:
                stats = self._solve_inplace(state, step, progress, alpha)
                break
            except Diverged:
                if keep is None:
                    raise
                state.__dict__.update(keep.__dict__)
                alpha *= RETRY_ALPHA
                retries += 1
        return replace(stats, retries=retries, seconds=time.perf_counter() - t0)

    def _solve_inplace(self, state: State, step: LoadStep, progress, alpha: float) -> StepStats:
        """One attempt at the step with the release factor `alpha` (see solve_step_inplace)."""
        t0 = time.perf_counter()
        scene = self.scene
        # solver.prepare_with = "paper": the consolidation by the paper's release as it stands
        paper = scene.solver.prepare_with == "paper" and step.friction == "preparation"
        N = state.n
        self._buffers(N)
        law = law_table(scene, step.friction)
        skin = scene.solver.skin or default_skin(state.r)
        n_walls = N_WALLS if state.has_walls else 0
        p = state.pairs
        if state.friction != step.friction:  # a new law: forces obey it from now on
            reset_forces(p.delta, p.j, p.n, N, law, p.fn, p.ft)
            state.friction = step.friction
        p.reset_accumulators_inplace()
        if state.water is not None:
            drainage_inplace(state, step.undrained)
        size0 = state.box_size() if state.has_walls else None
        self._apply_boundary_increment_inplace(state, step, law,
                                               scene.solver.predictor == "affine" and not paper)
        p = state.pairs = rebuild(state.pairs, state.x, state.r, state.wall_pos, n_walls, skin, law,
                                  state.period)
        rebuilds = 1
        x_ref = state.x.copy()
        wall_ref = state.wall_pos.copy()
        Minv = np.linalg.inv(step.M)
        cases = np.zeros(4, np.int64)
        self._landing = ((np.zeros(1, np.int64), np.zeros(len(self.scale), np.int64))
                         if scene.solver.landing and not paper else None)
        params = self.params.copy()
        params[K.ALPHA] = alpha
        cycles = 0
        total = 0
        cap = scene.solver.max_iter
        two = fire = None
        method = "jacobi" if paper else scene.solver.method
        if method == "twolevel" or (method == "fire" and scene.solver.coarse):
            boundary, water = step_boundary(state, step)
            two = TwoLevel(self, state, step, law, Minv, boundary, water, 0.5 * skin)
        if method == "fire":
            fire = self._fire_state()
        # a periodic cell's stress-controlled modes: met between relaxations
        cell = CellControl.of(state, step, law)
        while True:
            block = min(BLOCK if two is None else two.begin_inplace(), cap - total)
            if fire is not None and two is not None and two.pending is not None:
                self._fire_rest(fire)  # a correction moved the state: FIRE from rest
            if fire is None:
                status = self._iterate(state, step, law, Minv, params, block, x_ref, wall_ref,
                                       0.5 * skin, cases)
            else:
                status = self._fire_iterate(state, step, law, Minv, params, block, x_ref,
                                            wall_ref, 0.5 * skin, cases, fire)
            total += int(self.info[K.ITERATIONS])
            if two is not None and two.end_inplace(status):
                if fire is not None:  # the state was taken back: FIRE from rest
                    self._fire_rest(fire)
                continue
            residual = float(np.sqrt(self.info[K.FMAX]))
            worst = int(self.info[K.WORST])
            serr = float(self.info[K.SERR])
            if progress is not None:
                progress(total, residual, serr)
            if status == K.CONVERGED:
                if cell is not None:  # the relaxed cell against its stress targets
                    err, cell_err = cell.error(state)
                    if cell_err > scene.solver.stress_tol:
                        apply_cell_gradient_inplace(
                            state, cell_gradient(*cell.correction(state, err)), law,
                            scene.output.energy)
                        p = state.pairs = rebuild(p, state.x, state.r, state.wall_pos,
                                                  n_walls, skin, law, state.period)
                        x_ref[:] = state.x
                        wall_ref[:] = state.wall_pos
                        rebuilds += 1
                        if fire is not None:
                            self._fire_rest(fire)
                        if total >= cap or cell.exhausted:
                            self.info[K.SERR] = cell_err  # the message names the cell's
                            self._not_converged(state, step, total)
                        continue
                break
            if status == K.NOT_FINITE:
                raise Diverged(f"loading step {state.step + 1}: a force stopped being finite "
                                  f"after {total} iterations (grain {worst})")
            if status in (K.NEEDS_REBUILD, K.BLOCK_DONE):
                self._check_diverged(state, step, total, alpha)
            if status == K.CYCLE:
                # NOTE: departure from the paper, which keeps alpha constant. Contacts that
                # open and close in turn can lock the Jacobi release into a two-cycle at
                # alpha = 0.75; with solver.cycle_guard alpha is then lowered by CYCLE_ALPHA
                # for the rest of this step, down to a quarter of its value, and the record
                # says so (columns alpha, cycles).
                cycles += 1
                if scene.solver.cycle_guard:
                    params[K.ALPHA] = max(params[K.ALPHA] * CYCLE_ALPHA, 0.25 * alpha)
                continue
            if status == K.NEEDS_REBUILD:
                p = state.pairs = rebuild(p, state.x, state.r, state.wall_pos, n_walls, skin, law,
                                          state.period)
                x_ref[:] = state.x
                wall_ref[:] = state.wall_pos
                rebuilds += 1
                continue
            if total >= cap:
                self._not_converged(state, step, total)
        add_step_strain_inplace(state, size0, step.d_eps)
        serr = float(self.info[K.SERR])
        if cell is not None:
            state.eps += cell.applied[:2]
            serr = cell_err
        residual = float(np.sqrt(self.info[K.FMAX]))
        ctl = fire.ctl if fire is not None else np.zeros(K.FIRE_SLOTS)
        return StepStats(total, residual, int(self.info[K.WORST]), serr, rebuilds,
                         time.perf_counter() - t0, cases=cases,
                         alpha=float(params[K.ALPHA]),
                         cycles=cycles, corrections=0 if two is None else two.corrections,
                         tried=0 if two is None else two.tried,
                         factorisations=0 if two is None else two.factorisations,
                         fire_restarts=int(ctl[K.RESTARTS]),
                         fire_dt=float(ctl[K.DT_SUM] / total) if total else 0.0,
                         fire_capped=int(ctl[K.CAPPED]),
                         landed=int(ctl[K.LANDED]) + (0 if self._landing is None
                                                      else int(self._landing[0][0])))

    def _not_converged(self, state: State, step: LoadStep, total: int) -> None:
        scene = self.scene
        raise ConvergenceError(
            f"loading step {state.step + 1} (stage {step.stage + 1} \"{step.kind}\", step "
            f"{step.index + 1}): not converged after {total} iterations: max |F| = "
            f"{np.sqrt(self.info[K.FMAX]):.4g} dyn at grain {int(self.info[K.WORST])} "
            f"(a = {scene.solver.accuracy:g} dyn), stress error {self.info[K.SERR]:.4g} dyn/cm "
            f"(stress_tol = {scene.solver.stress_tol:g})")

    def _check_diverged(self, state: State, step: LoadStep, total: int, alpha: float) -> None:
        """Stop with SolverError when the release has diverged (alpha too large for the
        packing, say): a position that is not finite, or a contact overlapping by more than
        OVERLAP_MAX of its smaller radius (no equilibrium of the law has that)."""
        p = state.pairs
        if not np.isfinite(state.x).all():
            bad = int(np.argmax(~np.isfinite(state.x).all(axis=1)))
            raise Diverged(f"loading step {state.step + 1}: the release diverged after "
                           f"{total} iterations: grain {bad}'s position is not finite")
        c, share = largest_overlap(state)
        if share > OVERLAP_MAX:
            i, j = int(p.i[c]), int(p.j[c])
            other = f"grain {j}" if j < state.n else f"wall {j - state.n}"
            raise Diverged(
                f"loading step {state.step + 1}: the release diverged after {total} "
                f"iterations: grain {i} overlaps {other} by {share:.3g} of the "
                f"smaller radius ({self._divergence_advice(step, alpha)})")

    def _divergence_advice(self, step: LoadStep, alpha: float) -> str:
        """What to change after a divergence, from what was measured.

        NOTE: an equilibrium at a boundary stress sigma [dyn/cm] presses a contact by about
        sigma d (d the mean diameter: exact for a square lattice of equal discs), an
        overlap sigma d / kn, which is 2 sigma / kn of a radius. When that alone reaches
        half of OVERLAP_MAX, no alpha can help: the load is beyond the stiffness."""
        sigma = float(np.max(np.abs(step.target[step.stress_mode]), initial=0.0))
        kn = float(law_table(self.scene, step.friction)[0, 0])
        need = 2.0 * sigma / kn if kn > 0 else np.inf
        if need >= 0.5 * OVERLAP_MAX:
            return (f"the load is beyond the stiffness: a boundary stress of {sigma:.4g} "
                    f"dyn/cm on contacts of kn = {kn:.4g} dyn/cm needs overlaps of about "
                    f"2 sigma / kn = {need:.3g} of a radius, where {OVERLAP_MAX:g} is the "
                    "most any equilibrium has; raise kn or lower the load, not alpha")
        return (f"alpha = {alpha:g}; the stage's boundary stress {sigma:.4g} dyn/cm needs "
                f"overlaps of only about {need:.2g} of a radius: lower solver.alpha")

    def _arrays(self, state, step, law, Minv, block, x_ref, wall_ref, half_skin, cases):
        """What the iteration kernels take by name: grains, contacts, boundary (with the
        boundary kernel for the parts this step has: walls drained or undrained, or
        boundary discs held in place), the stopping test of one block, the work arrays."""
        kind, water = step_boundary(state, step)
        stop = K.Stop(self.a2, self.scene.solver.stress_tol, block, x_ref, wall_ref, half_skin)
        return (grains_of(state), contacts_of(state.pairs, law),
                boundary_of(state, step, kind, water, Minv, self.wparams), stop,
                self.work(cases))

    def work(self, cases=None) -> K.Work:
        """The solver's work arrays by name (`gem.kernels.Work`); cases (4,) int64 counts the
        release's cases (a fresh one when None)."""
        return K.Work(self.F, self.S, self.nc, self.last_c, self.wall_force, self.wall_k,
                      self.dwall, self.sigma, self.err, self.dX,
                      np.zeros(4, np.int64) if cases is None else cases, self.info, self.scale)

    def _iterate(self, state, step, law, Minv, params, block, x_ref, wall_ref, half_skin,
                 cases):
        """One block of Jacobi iterations (gem.kernels.iterate)."""
        g, c, b, stop, work = self._arrays(state, step, law, Minv, block, x_ref, wall_ref,
                                           half_skin, cases)
        return K.iterate(g, c, b, params, stop, work, self.dX_prev, self.scene.output.energy,
                         self._landing)

    def _fire_state(self) -> K.FireState:
        """FIRE from rest at a loading step's start: v = 0, dt = fire_dt_start, the mixing
        at fire_a_start. Nothing of it outlives the step, so a run resumed from a recorded
        step goes on exactly."""
        fire = K.FireState(self.v, self.vwall, np.zeros(K.FIRE_SLOTS))
        self._fire_rest(fire)
        return fire

    def _fire_rest(self, fire: K.FireState) -> None:
        """FIRE from rest (v = 0, dt and the mixing at their starts), its counts kept."""
        fire.v[:] = 0.0
        fire.vwall[:] = 0.0
        fire.ctl[K.DT] = self.fire.dt_start
        fire.ctl[K.MIX] = self.fire.a_start
        fire.ctl[K.NPOS] = 0.0

    def _fire_iterate(self, state, step, law, Minv, params, block, x_ref, wall_ref, half_skin,
                      cases, fire):
        """One block of FIRE iterations (gem.kernels.fire_iterate)."""
        g, c, b, stop, work = self._arrays(state, step, law, Minv, block, x_ref, wall_ref,
                                           half_skin, cases)
        return K.fire_iterate(g, c, b, params, self.fire, stop, work, fire,
                              self.scene.output.energy)

    def _apply_boundary_increment_inplace(self, state: State, step: LoadStep, law,
                                          affine: bool = False):
        """Move strain-controlled boundaries by the step's increment (Eq. 16-17), and update
        contact forces from that motion as from any other."""
        de = step.d_eps
        if state.cell:
            # NOTE: a periodic cell has no boundary to move alone: the increment deforms
            # the cell and moves every grain with it (the affine start, whatever
            # solver.predictor says), and the release finds the grains' departure from it
            if de.any() or step.d_gamma_xy:
                apply_cell_gradient_inplace(state, cell_gradient(de, step.d_gamma_xy), law,
                                            self.scene.output.energy)
            return
        if not de.any():
            return
        # NOTE: solver.predictor = "affine" moves the free grains by the increment's affine
        # map as well (issue 20 part 3); the paper moves the boundary only.
        dX, dwall = boundary_increment(state, de, affine)
        p = state.pairs
        K.move_and_update(grains_of(state), contacts_of(p, law), dX, dwall, state.wall_pos,
                          state.period, self.scene.output.energy)
