"""pymunk (Chipmunk2D) on the shared scene, state and protocols: a qualitative reference.

pymunk's own engine does the work: its broad phase, its integrator, its impulse-based
contact solver with slop and bias, Coulomb friction on rigid contacts and no tangential
spring. What is shared: the scene, the state it starts from and writes back, the loading
programme, the boundary increment of a strain step and the wall update of stress-controlled
modes (granular.boundary.kernels, with the scene's kn as the walls' stiffness, since rigid
contacts have none). Contact forces are pymunk's impulses over the time step.

Friction: Chipmunk combines two shapes' friction as their product, so every disc gets
sqrt(tan phi_dd) and every wall tan phi_dw / sqrt(tan phi_dd): each contact then has the
scene's coefficient.

    >>> from dem_reference.pymunk_solver import PymunkSolver         # doctest: +SKIP
    >>> stats = PymunkSolver(scene, state).solve_step_inplace(state, step)
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from dem_reference.settings import PymunkSettings
from dem_reference.solver import masses
from granular import record
from granular.boundary.kernels import HOLD, WALLS, WALLS_UNDRAINED, boundary_update
from granular.contact.pairs import rebuild
from granular.errors import ConvergenceError, InputError, SolverError
from granular.protocols import STAGE_KINDS, LoadStep
from granular.scene import Scene
from granular.solvers import DYNAMIC_COLUMNS
from granular.contact.law import law_table
from granular.state import (N_WALLS, State, add_step_strain_inplace, boundary_increment,
                            default_skin, drainage_inplace, point_loads)

AXIS = ((1.0, 0.0), (1.0, 0.0), (0.0, 1.0), (0.0, 1.0))  # direction each wall moves along


@dataclass(frozen=True)
class PymunkStepStats(record.StepStats):
    """One loading step run by pymunk (iterations = time steps). residual and
    unbalanced_ratio are measured on pymunk's own last impulses (force = impulse / dt) and
    the body forces: its COLUMNS."""
    COLUMNS: ClassVar[dict] = {
        **DYNAMIC_COLUMNS,
        "mean_speed": ("cm/s", "mean speed of the grains at the end of the step", np.float64),
        "unbalanced_ratio": ("-", "mean abs(resultant) / mean normal force, of pymunk's last impulses / dt", np.float64),
    }
    dt: float = 0.0
    time: float = 0.0
    kinetic_energy: float = 0.0
    mean_speed: float = 0.0
    unbalanced_ratio: float = 0.0
    servo_capped: int = 0


class PymunkSolver:
    """The scene's discs as pymunk bodies between four kinematic walls.

    Parameters
    ----------
    scene : validated scene with materials.density ([pymunk] optional)
    state : the state it starts from (positions, rotations, walls); velocities start at 0
    """

    name = "pymunk"

    def __init__(self, scene: Scene, state: State):
        import pymunk
        self._pm = pymunk
        if scene.settings_of("pymunk") is None:
            scene = scene.with_settings("pymunk", PymunkSettings())
        self.scene = scene
        src = scene.path or scene.name
        if not state.has_walls:
            raise InputError(f"{src}: boundary.kind: pymunk runs scenes with walls only")
        rho = scene.materials.density
        if rho is None:
            raise InputError(f"{src}: materials.density: required by pymunk (grain density "
                             "[g/cm^3]; the paper's grains: 2.53)")
        mat = scene.materials
        undrained = [k for k, st in enumerate(scene.stages) if STAGE_KINDS[st.kind].undrained]
        if undrained:
            raise InputError(f"{src}: stages[{undrained[0]}].kind: pymunk's rigid contacts "
                             "cannot carry the undrained test's volume changes (about 1e-5 cm "
                             "of wall travel); use constant_volume_shear, its Kw -> infinity "
                             "limit")
        if mat.disc_disc.cohesion or mat.disc_wall.cohesion:
            raise InputError(f"{src}: materials: pymunk has no cohesion; set cohesion = 0")
        self.settings = ps = scene.settings_of("pymunk")
        self.m = masses(scene, state.r, scale=1.0, who="pymunk")
        self.space = None
        self._friction = None
        self.wall_force = np.zeros(N_WALLS)
        self.wall_k = np.zeros(N_WALLS)
        self.dwall = np.zeros(N_WALLS)
        self.sigma = np.zeros(2)
        self.err = np.zeros(2)
        self.wparams = np.array([ps.servo_gain, ps.servo_step_max, mat.disc_wall.kn])
        self._no_water = np.zeros(4)

    def _build(self, state: State) -> None:
        """A new pymunk space from the state: discs at their positions, rotations and
        velocities (state.v, state.om; at rest when None), kinematic walls at theirs.

        NOTE: built afresh for every loading step, so that a step depends on the state
        alone: pymunk's contact cache (its warm-start impulses) is not kept from one
        loading step to the next, and a run resumed from its file goes on exactly as the
        uninterrupted run (granular.start.restore_state)."""
        pymunk = self._pm
        ps, scene = self.settings, self.scene
        rho = scene.materials.density
        sp = pymunk.Space()
        sp.iterations = ps.iterations
        sp.collision_slop = ps.slop
        sp.collision_bias = ps.bias
        sp.damping = ps.damping
        if scene.body_force is not None:
            bf = scene.body_force
            g = bf.weight_per_area / rho
            sp.gravity = (g * bf.direction[0], g * bf.direction[1])
        self.space = sp
        self.bodies, self.discs = [], []
        for a in range(state.n):
            # a held rotation: an infinite moment of inertia, which no moment turns
            b = pymunk.Body(float(self.m[a]), math.inf if state.fixed[a] else
                            float(0.5 * self.m[a] * state.r[a] ** 2))
            b.position = (float(state.x[a, 0]), float(state.x[a, 1]))
            b.angle = float(state.w[a])
            if state.v is not None:
                b.velocity = (float(state.v[a, 0]), float(state.v[a, 1]))
                b.angular_velocity = float(state.om[a])
            c = pymunk.Circle(b, float(state.r[a]))
            c.elasticity = 0.0
            c.grain = a
            sp.add(b, c)
            self.bodies.append(b)
            self.discs.append(c)
        # the scene's point forces and moments, given to their bodies before every time
        # step (Chipmunk clears a body's force after each)
        pt = point_loads(scene, state.r, state.kinematic)
        self._loads = [(self.bodies[a], (float(pt[a, 0]), float(pt[a, 1])),
                        float(pt[a, 2] * state.r[a])) for a in np.flatnonzero(pt.any(axis=1))]
        # walls: kinematic bodies with a segment along the inside face
        W, H = state.box_size()
        L = 4.0 * max(W, H)
        self.walls, self.wall_shapes = [], []
        for k in range(N_WALLS):
            b = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            if k < 2:
                seg = pymunk.Segment(b, (0.0, -L), (0.0, L), 0.0)
                b.position = (float(state.wall_pos[k]), 0.5 * (state.wall_pos[2] + state.wall_pos[3]))
            else:
                seg = pymunk.Segment(b, (-L, 0.0), (L, 0.0), 0.0)
                b.position = (0.5 * (state.wall_pos[0] + state.wall_pos[1]), float(state.wall_pos[k]))
            seg.elasticity = 0.0
            seg.wall = k
            sp.add(b, seg)
            self.walls.append(b)
            self.wall_shapes.append(seg)
        self._friction = None

    def _set_friction(self, law):
        key = (law[0, 2], law[1, 2])
        if key == self._friction:
            return
        t_dd, t_dw = key
        if t_dd == 0.0 and t_dw > 0.0:
            raise InputError(f"{self.scene.path or self.scene.name}: materials: pymunk "
                             "multiplies the shapes' friction, so wall friction needs disc "
                             "friction > 0")
        f = math.sqrt(t_dd)
        for c in self.discs:
            c.friction = f
        for s in self.wall_shapes:
            s.friction = t_dw / f if f > 0 else 0.0
        self._friction = key

    def _wall_forces(self, dt):
        """Normal force of the grains on each wall [dyn] and its number of contacts."""
        self.wall_force[:] = 0.0
        self.wall_k[:] = 0.0
        kn = self.scene.materials.disc_wall.kn
        for k, b in enumerate(self.walls):
            ax, ay = AXIS[k]
            acc = [0.0, 0]

            def visit(arb, acc=acc, ax=ax, ay=ay):
                j = arb.total_impulse
                acc[0] += abs(j.x * ax + j.y * ay)
                acc[1] += 1
            b.each_arbiter(visit)
            self.wall_force[k] = acc[0] / dt
            self.wall_k[k] = acc[1] * kn

    def _contact_forces(self, dt, into=None):
        """pymunk's contact forces of the last time step, impulse / dt on grain i of each
        pair (i, j) (j >= N: a wall), added into `into` when given; returns the mapping."""
        N = len(self.bodies)
        forces = {} if into is None else into
        for a, b in enumerate(self.bodies):
            def visit(arb, a=a):
                s1, s2 = arb.shapes
                other = s2 if getattr(s1, "grain", None) == a else s1
                j = getattr(other, "grain", None)
                j = N + other.wall if j is None else j
                if j <= a and j < N:
                    return
                imp = arb.total_impulse  # on the first shape's body
                sgn = 1.0 if getattr(s1, "grain", None) == a else -1.0
                f = forces.get((a, j), (0.0, 0.0))
                forces[(a, j)] = (f[0] + sgn * imp.x / dt, f[1] + sgn * imp.y / dt)
            b.each_arbiter(visit)
        return forces

    def _sync_out(self, state: State, law, forces):
        """Positions, rotations and walls into the state; the contact forces `forces`
        ((i, j) -> force on i, from `_contact_forces`) into its pair list (matched by
        (i, j); a pair pymunk loads counts as touching)."""
        if state.v is None:
            state.v = np.zeros((state.n, 2))
            state.om = np.zeros(state.n)
        for a, b in enumerate(self.bodies):
            state.x[a, 0], state.x[a, 1] = b.position.x, b.position.y
            state.w[a] = b.angle
            state.v[a, 0], state.v[a, 1] = b.velocity.x, b.velocity.y
            state.om[a] = b.angular_velocity
        state.wall_pos[:] = self._wall_positions()
        N = state.n
        skin = self.scene.solver.skin or default_skin(state.r)
        # a fresh list: the grains moved by pymunk, the forces come from its impulses
        p = state.pairs = rebuild(None, state.x, state.r, state.wall_pos, N_WALLS, skin, law)
        keys = p.i[:p.n] * (N + 4) + p.j[:p.n]
        index = {int(k): c for c, k in enumerate(keys)}
        p.fn[:p.n] = 0.0
        p.ft[:p.n] = 0.0
        missed = 0
        for (a, j), (fx, fy) in forces.items():
            c = index.get(a * (N + 4) + j)
            if c is None:
                missed += 1
                continue
            nx, ny = p.nx[c], p.ny[c]
            # force on i is -(p_n n + p_t t)
            pn = -(fx * nx + fy * ny)
            pt = -(fx * -ny + fy * nx)
            if pn > 0.0:
                p.fn[c] = pn
                p.ft[c] = pt
                p.delta[c] = max(p.delta[c], 1e-12)
        return missed

    def solve_step_inplace(self, state: State, step: LoadStep, progress=None) -> PymunkStepStats:
        """Run pymunk until the grains are quasi-static under `step` (mean speed below
        pymunk.speed_tol, stress error within solver.stress_tol), in place."""
        t0 = time.perf_counter()
        ps = self.settings
        law = law_table(self.scene, step.friction)
        self._build(state)
        self._set_friction(law)
        state.friction = step.friction
        if state.water is not None:
            drainage_inplace(state, step.undrained)
        if step.duration > 0.0:
            return self._motion_inplace(state, step, law, t0, progress)
        size0 = state.box_size()
        de = step.d_eps
        ramp = ps.ramp_steps if de.any() else 0
        _, ramp_dwall = boundary_increment(state, de)
        ramp_dwall /= max(ramp, 1)
        boundary = WALLS if not step.undrained else WALLS_UNDRAINED
        if not step.stress_mode.any():
            boundary = HOLD if not ramp else WALLS
        Minv = np.linalg.inv(step.M)
        dt = ps.dt
        n = 0
        capped = 0
        serr = 0.0
        mean_speed = np.inf
        kin = 0.0
        # NOTE: the walls' forces are pymunk's impulses over one time step, which jump with
        # every impact on a rigid contact; the servo and the stopping test read their
        # exponential mean over force_window steps (one step: the raw impulses). With the
        # raw impulses the 400-disc shipped scene never consolidated (docs/dem.md).
        # The step ends on the mean over a last window of force_window steps: the contact
        # forces recorded are that window's mean impulses over dt, and the stopping test
        # is met by them (the window starts again when it is not).
        keep = 1.0 / ps.force_window
        mean_force = None
        window = None      # (time step it ends at, summed contact forces, summed wall forces)
        while True:
            self._wall_forces(dt)
            if mean_force is None:
                mean_force = self.wall_force.copy()
            else:
                mean_force += keep * (self.wall_force - mean_force)
            self.wall_force[:] = mean_force
            wpos = self._wall_positions()
            serr = boundary_update(boundary, self.wall_force, self.wall_k, wpos, Minv,
                                   step.stress_mode, step.target, self.wparams,
                                   self._no_water, self.sigma, self.err, self.dwall)
            if np.abs(self.dwall).max() >= ps.servo_step_max * (1 - 1e-12):
                capped += 1
            if n < ramp:
                self.dwall += ramp_dwall
            for k, b in enumerate(self.walls):
                v = self.dwall[k] / dt
                b.velocity = (v * AXIS[k][0], v * AXIS[k][1])
            self._step(dt)
            n += 1
            if window is not None:
                self._contact_forces(dt, into=window[1])
                self._wall_forces(dt)
                window[2] += self.wall_force
                if n == window[0]:
                    self.wall_force[:] = window[2] / ps.force_window
                    wpos = self._wall_positions()
                    serr = boundary_update(boundary, self.wall_force, self.wall_k, wpos, Minv,
                                           step.stress_mode, step.target, self.wparams,
                                           self._no_water, self.sigma, self.err, self.dwall)
                    mean_speed, kin = self._speed(state, n)
                    if mean_speed <= ps.speed_tol and serr <= self.scene.solver.stress_tol:
                        break
                    window = None  # the loop's next pass reads the walls afresh
            if n % ps.check_every == 0 and window is None:
                mean_speed, kin = self._speed(state, n)
                if progress is not None:
                    progress(n, mean_speed, serr)
                if n >= ramp and mean_speed <= ps.speed_tol and serr <= \
                        self.scene.solver.stress_tol:
                    window = [n + ps.force_window, {}, np.zeros(N_WALLS)]
            if n >= ps.max_steps:
                raise ConvergenceError(
                    f"loading step {state.step + 1} (stage {step.stage + 1} \"{step.kind}\", "
                    f"step {step.index + 1}): pymunk not quasi-static after {n} time steps: "
                    f"mean speed {mean_speed:.3g} cm/s (speed_tol {ps.speed_tol:g}), stress "
                    f"error {serr:.4g} dyn/cm")
        for b in self.walls:
            b.velocity = (0.0, 0.0)
        forces = {key: (f[0] / ps.force_window, f[1] / ps.force_window)
                  for key, f in window[1].items()}
        self._sync_out(state, law, forces)
        ratio, residual, worst = self._unbalance(state, law)
        add_step_strain_inplace(state, size0, de)
        return PymunkStepStats(n, residual, worst, float(serr), 1, time.perf_counter() - t0,
                               dt, n * dt, kin, mean_speed, ratio, capped)

    def _step(self, dt):
        for b, f, m in self._loads:
            b.force = f
            b.torque = m
        self.space.step(dt)

    def _motion_inplace(self, state, step, law, t0, progress) -> PymunkStepStats:
        """A step of free motion (a `motion` stage): the step's duration in n =
        ceil(duration / dt) equal time steps (at most pymunk.dt each), the walls held and
        no stopping test; the contact forces recorded are the last time step's impulses
        over it."""
        ps = self.settings
        n = max(1, math.ceil(step.duration / ps.dt * (1.0 - 1e-12)))
        dt = step.duration / n
        for b in self.walls:
            b.velocity = (0.0, 0.0)
        mean_speed, kin = 0.0, 0.0
        for k in range(n):
            self._step(dt)
            if (k + 1) % ps.check_every == 0 or k + 1 == n:
                mean_speed, kin = self._speed(state, k + 1)
                if progress is not None:
                    progress(k + 1, mean_speed, 0.0)
        self._sync_out(state, law, self._contact_forces(dt))
        ratio, residual, worst = self._unbalance(state, law)
        ratio = ratio if math.isfinite(ratio) else 0.0  # no contact: see DEMSolver's motion
        return PymunkStepStats(n, residual, worst, 0.0, 1, time.perf_counter() - t0, dt,
                               n * dt, kin, mean_speed, ratio, 0)

    def _wall_positions(self):
        """The walls' inside-face coordinates [x_left, x_right, y_bottom, y_top] [cm]."""
        return np.array([b.position.x if k < 2 else b.position.y
                         for k, b in enumerate(self.walls)])

    def _speed(self, state, n):
        """(mean speed [cm/s], kinetic energy [erg]) of the grains; refuses non-finite
        velocities."""
        v = np.array([(b.velocity.x, b.velocity.y) for b in self.bodies])
        if not np.all(np.isfinite(v)):
            raise SolverError(f"loading step {state.step + 1}: pymunk's velocities "
                              f"stopped being finite at time step {n}")
        speed = np.sqrt((v ** 2).sum(1))
        return float(speed.mean()), float(0.5 * np.sum(self.m * speed ** 2))

    def _unbalance(self, state, law):
        """(unbalanced ratio, max |resultant| [dyn], its grain) of pymunk's last contact
        forces and the body forces (numpy: once a loading step)."""
        from dem_reference import kernels as K
        from granular import analysis
        p = state.pairs
        F = analysis.residuals(state)  # the fixing force, minus the resultant: same norms
        ratio, res, worst = K.unbalance(F, state.kinematic, state.fixed,
                                        np.zeros(state.n, np.int64), p.i,
                                        p.j, p.fn, p.delta, p.n)
        return float(ratio), float(res), int(worst)
