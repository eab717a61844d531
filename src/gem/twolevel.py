"""The accelerated GEM release (solver.method = "twolevel"): the paper's Jacobi release,
with global corrections from the assembled stiffness between short runs of it.

Same loading-step problem, same stopping test as the Jacobi release (gem.solver): every
free grain F^t F <= a^2 (Eq. 15) and every stress-controlled mode within `stress_tol`,
forces from the one contact law after every move. The Jacobi release is a damped
block-Jacobi iteration on the global stiffness K = sum_c B_c^T D_c B_c, whose diagonal
blocks are the grains' own S (Eq. 7): it removes an error that varies from grain to grain
in a few iterations, but an error that varies slowly across the specimen (a wall that has
moved, a pressure that has changed) only in a number of iterations that grows with the
size of the packing. A global correction removes that error in one move:

1. the correction: F and the stress errors of the current state; the move of every
   supported grain (two or more contacts) and of the stress-controlled wall modes that the
   linear model of the current contact network says brings them to zero. The model is the
   tangent of the law: contacts at the Coulomb cap slide (no tangential stiffness, p_t
   follows tan(phi) p_n), the others stick, open contacts are left out, and the water's
   Kw / n couples the wall modes in undrained steps (a 2 x 2 Schur system with one unit
   response per mode). Each grain's move is capped at half the neighbour skin.
2. the smoothing: `coarse_every` Jacobi iterations, the paper's release unchanged (cases a
   to d, the boundary update, the limit-cycle guard). They settle what the model got wrong
   locally: contacts that opened, closed or changed between sticking and sliding, and the
   rattlers, which the model leaves out and the release carries to support (cases b, c).
3. the test: the correction is kept only when, after the smoothing, the residual
   sum (|F| / a)^2 + sum (err / stress_tol)^2 is below its value before the correction;
   otherwise the state is taken back (the correction and its smoothing undone) and the
   Jacobi release goes on alone, with the next correction tried after a wait that doubles
   with each refusal and halves with each kept correction (1 to WAIT_MAX runs of
   `coarse_every` iterations). No correction is made while those taken back have cost
   more than WASTE_SHARE of the step's work so far, both counted in Jacobi iterations (a
   factorisation as FACTOR_COST of them), so that every decision, and the run, is
   reproducible whatever the machine's load. A collapse step is a mechanism
   that no linear model of the current network sees: there the method falls back on the
   Jacobi release by itself, and the record counts both (columns corrections,
   corrections_tried, factorisations).

The model is factorised once (sparse LU, scipy's SuperLU with COLAMD ordering) and reused by
the following corrections of the step (one back-substitution each) until a correction
is refused or the pair list is rebuilt; then it is built again from the current network.

NOTE: sliding contacts make K singular along the free modes they open (a grain whose
contacts all slide can roll); the model adds coarse_damping times K's elastic diagonal
(kt on every contact) to K, a Levenberg-Marquardt damping that bounds those moves.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from granular.contact.law import COHESION, KN, KT, TAN_PHI
from gem import kernels as K
from granular.arrays import contacts_of, grains_of
from granular.boundary.kernels import A_SOLID, KW, log_strain_moves, water_stiffness
from granular.contact.kernels import move_and_update
from granular.stiffness import assemble, blocks

__all__ = ["CoarseModel", "TwoLevel"]

FLOOR = 1e-6       # least damping of a DOF, share of the largest elastic diagonal entry
STEP_SHARE = 0.9   # largest move of a grain or wall in one correction, share of half the skin
HELD = 1e8         # stiffness pinning a held rotation in the model, share of the stiffest entry
WASTE_SHARE = 0.1  # corrections stop while those taken back have cost more than this share
#                    of the step's work so far ...
FACTOR_COST = 200  # ... a model's factorisation counted as this many Jacobi iterations (its
#                    measured cost: 4 ms at 400 discs, 20 ms at 2,000, 120 ms at 8,000,
#                    against 0.03, 0.11 and 0.57 ms an iteration)
WAIT_MAX = 64      # most runs of coarse_every Jacobi iterations between two tries ...
BLOCK_MAX = 4096   # ... made in runs of at most this many
SLIDE_TOL = 1e-9   # |p_t| >= (1 - SLIDE_TOL) of the Coulomb cap: the contact slides


class _Snapshot:
    """Everything a correction and its smoothing change, to take them back."""

    def __init__(self, state):
        p = state.pairs
        n = p.n
        self.pairs = p
        self.x = state.x.copy()
        self.w = state.w.copy()
        self.wall = state.wall_pos.copy()
        self.water = None if state.water is None else state.water.copy()
        self.arrays = [a[:n].copy() for a in (p.nx, p.ny, p.delta, p.fn, p.ft, p.acc, p.du)]

    def restore_inplace(self, state):
        state.pairs = p = self.pairs
        n = p.n
        state.x[:] = self.x
        state.w[:] = self.w
        state.wall_pos[:] = self.wall
        if self.water is not None:
            state.water[:] = self.water
        for dst, src in zip((p.nx, p.ny, p.delta, p.fn, p.ft, p.acc, p.du), self.arrays):
            dst[:n] = src


def wall_travel(wall_pos, Minv) -> np.ndarray:
    """(4, 2): each wall's inward travel [cm] per unit move of mode m, linearised (a pair of
    walls moves inwards by L_across eps / 2 each, eps = Minv dz)."""
    W = wall_pos[1] - wall_pos[0]
    H = wall_pos[3] - wall_pos[2]
    h = np.zeros((4, 2))
    h[0:2, :] = 0.5 * W * Minv[0, :]
    h[2:4, :] = 0.5 * H * Minv[1, :]
    return h


def wall_moves(wall_pos, Minv, dz) -> np.ndarray:
    """Wall displacements of a mode move dz, as the boundary kernel applies them."""
    de = Minv @ dz
    dwall = np.zeros(4)
    log_strain_moves(wall_pos, de[0], de[1], dwall)
    return dwall


class CoarseModel:
    """The factorised linear model of one contact network (see the module text).

    NOTE: an active-set iteration (left out the contacts the model's move would open,
    switch those whose p_t would pass the cap to sliding, factorise again until the set
    holds) was tried and dropped: in a consolidation increment at 2,000 discs it needed
    four factorisations a model, changed hundreds of contacts each time and took 2.9 s
    against 0.4 s for one factorisation and the Jacobi smoothing (benchmarks, Dec 2026).

    Parameters
    ----------
    solver : the GEMSolver, whose work arrays hold F, the contact counts and the wall
        forces of the current state (`merit` has just run)
    state, step, law, Minv : the loading step being solved
    damping : coarse_damping, the share of K's elastic diagonal added to K [-]
    """

    def __init__(self, solver, state, step, law, Minv, damping: float):
        N = state.n
        p = state.pairs
        self.pairs = p
        self.N = N
        self.damping = damping
        self.sup = sup = (solver.nc >= 2) & ~state.kinematic
        self.S_diagonal = solver.S[sup][:, (0, 3, 5)].ravel()  # S11, S22, S33
        self.n_sup = int(sup.sum())
        self.pos = np.full(N, -1)
        self.pos[sup] = np.arange(self.n_sup)
        self.modes = np.flatnonzero(step.stress_mode) if state.has_walls else np.zeros(0, int)
        self.contacts = blocks(state, law)
        a, i, j, Bi, Bj, D, wall = self.contacts
        cls = wall.astype(int)
        self.kn, self.kt = law[cls, KN], law[cls, KT]
        self.tan_phi, self.coh = law[cls, TAN_PHI], law[cls, COHESION]
        fn, ft = p.fn[a], p.ft[a]
        sliding = np.abs(ft) >= (fn * self.tan_phi + self.coh) * (1.0 - SLIDE_TOL)
        self._factorise(state, Minv, sliding)
        self.uses = 0

    def _factorise(self, state, Minv, sliding):
        N = self.N
        p = state.pairs
        a, i, j, Bi, Bj, D, wall = self.contacts
        ft = p.ft[a]
        Dm = np.zeros((len(a), 2, 2))
        Dm[:, 0, 0] = self.kn
        Dm[:, 1, 1] = np.where(sliding, 0.0, D[:, 1])
        Dm[:, 1, 0] = np.where(sliding, np.sign(ft) * self.tan_phi * self.kn, 0.0)
        Kf = assemble(N, i, j, Bi, Bj, Dm, keep=self.sup)
        # Levenberg-Marquardt damping on the elastic diagonal: that of each grain's own S
        # (Eq. 7, kt on every touching contact), as `merit` left it in the solver's S
        d = self.S_diagonal
        # a rotation that no contact resists (kt = 0 everywhere on the grain) has a zero
        # diagonal: it gets the damping of the stiffest entry times FLOOR
        d = np.maximum(d, FLOOR * float(d.max(initial=0.0)))
        d = self.damping * d
        # a held rotation (scene [[discs]] fixed_rotation): its DOF pinned by a stiffness
        # HELD times the stiffest entry, so the model moves it by nothing to round-off
        held = 3 * self.pos[self.sup & state.fixed] + 2
        d[held] += HELD * float(self.S_diagonal.max(initial=0.0))
        Kf = (Kf + sp.diags(d)).tocsc()
        self.lu = spla.splu(Kf, permc_spec="COLAMD")
        # the response of the supported grains to a unit move of each wall mode
        self.X_modes = np.zeros((3 * self.n_sup, 2))
        if self.modes.size:
            h = wall_travel(state.wall_pos, Minv)
            G = np.zeros((3 * self.n_sup, len(self.modes)))
            k = p.j[a][wall] - N
            on = self.sup[i[wall]]
            rows = 3 * self.pos[i[wall][on]]
            for col, m in enumerate(self.modes):
                f = (self.kn[wall] * h[k, m])[on, None] * Bi[wall, 0, :][on]
                np.add.at(G[:, col], (rows[:, None] + np.arange(3)).ravel(), f.ravel())
            X = self.lu.solve(-G)
            for col, m in enumerate(self.modes):
                self.X_modes[:, m] = X[:, col]

    def solve(self, solver, state, Minv, boundary):
        """(dX (N, 3), dz (2,)): the model's move for the F and stress errors in the
        solver's work arrays."""
        s = solver
        sup = self.sup
        X0 = self.lu.solve(-s.F[sup].ravel())
        dz = np.zeros(2)
        if self.modes.size:
            dz[self.modes] = self._mode_moves(s, state, Minv, boundary, X0)
        dX = np.zeros((self.N, 3))
        dX[sup] = (X0 + self.X_modes @ dz).reshape(-1, 3)
        dX[state.fixed, 2] = 0.0
        return dX, dz

    def correct_inplace(self, solver, state, law, Minv, boundary, half_skin) -> None:
        """Move the state by one correction, in place."""
        p = state.pairs
        dX, dz = self.solve(solver, state, Minv, boundary)
        lim = STEP_SHARE * half_skin
        move = np.maximum(np.hypot(dX[:, 0], dX[:, 1]), np.abs(dX[:, 2]))
        over = move > lim
        if over.any():
            dX[over] *= (lim / move[over])[:, None]
        dwall = np.zeros(4)
        if self.modes.size:
            lin = float(np.abs(wall_travel(state.wall_pos, Minv) @ dz).max())
            if lin > lim:  # scaled in mode space, so that the move keeps its direction
                dz *= lim / lin
            dwall = wall_moves(state.wall_pos, Minv, dz)
        move_and_update(grains_of(state), contacts_of(p, law), dX, dwall, state.wall_pos,
                        state.period, solver.scene.output.energy)
        self.uses += 1

    def _mode_moves(self, s, state, Minv, boundary, X0):
        """dz of the stress-controlled modes: the linearised boundary stresses
        s = M^-T sigma (+ u undrained) meet their targets with the grains following."""
        N = self.N
        p = state.pairs
        a, i, j, Bi, Bj, D, wall = self.contacts
        iw = i[wall]
        k = p.j[a][wall] - N
        kn = self.kn[wall]
        nrm = Bi[wall, 0, :]
        W = state.wall_pos[1] - state.wall_pos[0]
        H = state.wall_pos[3] - state.wall_pos[2]
        ax = k // 2                                       # 0: left/right, 1: bottom/top
        across = np.where(ax == 0, 2.0 * H, 2.0 * W)      # sigma_x = F / 2H, sigma_y = F / 2W
        on = self.pos[iw] >= 0
        h = wall_travel(state.wall_pos, Minv)
        sig_eff = np.array([0.5 * (s.wall_force[0] + s.wall_force[1]) / H,
                            0.5 * (s.wall_force[2] + s.wall_force[3]) / W])

        def dsigma(Xc, m):
            """(2,) axis stress change for grain moves Xc and a unit move of mode m."""
            out = np.zeros(2)
            dd = np.zeros(len(iw))
            Xg = Xc.reshape(-1, 3)
            dd[on] = np.einsum("ck,ck->c", nrm[on], Xg[self.pos[iw[on]]])
            if m is not None:
                dd += h[k, m]
            np.add.at(out, ax, kn * dd / across)
            if m is not None:
                de = Minv[:, m]
                out[0] += sig_eff[0] * de[1]   # H shrinks by H de_y
                out[1] += sig_eff[1] * de[0]
                if boundary == K.WALLS_UNDRAINED:
                    A = W * H
                    out += water_stiffness(state.water[KW], A, A - state.water[A_SOLID]) * \
                        (de[0] + de[1])
            return out

        modes = self.modes
        base = (Minv.T @ dsigma(X0, None))[modes]
        A = np.zeros((len(modes), len(modes)))
        for c, m in enumerate(modes):
            A[:, c] = (Minv.T @ dsigma(self.X_modes[:, m], m))[modes]
        if not np.isfinite(A).all() or np.linalg.cond(A) > 1e12:
            # no wall touches a supported grain (a loose packing): the walls are left to
            # the Jacobi release's own update
            return np.zeros(len(modes))
        return np.linalg.solve(A, s.err[modes] - base)


def merit(solver, state, step, law, Minv, boundary, water) -> float:
    """sum over free grains (|F| / a)^2 + sum over stress-controlled modes
    (err / stress_tol)^2 of the current state; leaves F, S, the counts and the wall arrays
    of that state in the solver's work arrays."""
    s = solver
    p = state.pairs
    K.residuals(grains_of(state), contacts_of(p, law), s.work())
    K.boundary_update(boundary, s.wall_force, s.wall_k, state.wall_pos, Minv,
                      step.stress_mode, step.target, s.wparams, water, s.sigma, s.err, s.dwall)
    return _merit_of_work_arrays(s, state, step)


def _merit_of_work_arrays(s, state, step) -> float:
    f = s.F[~state.kinematic]
    e = s.err[np.flatnonzero(step.stress_mode)] if state.has_walls else np.zeros(0)
    return (float(np.sum(f * f)) / s.a2
            + float(np.sum(e * e)) / s.scene.solver.stress_tol ** 2)


class TwoLevel:
    """When the corrections run within one loading step, and what they did.

    begin_inplace() before a run of Jacobi iterations makes a correction when one is due;
    end_inplace() after the run keeps it or takes it back. corrections: kept corrections;
    tried: corrections made; factorisations: models built."""

    def __init__(self, solver, state, step, law, Minv, boundary, water, half_skin):
        self.solver = solver
        self.args = (state, step, law, Minv)
        self.boundary, self.water = boundary, water
        self.half_skin = half_skin
        self.model = None
        self.wait = 0
        self.backoff = 1
        self.pending = None
        self.corrections = 0
        self.tried = 0
        self.factorisations = 0
        self.work = 0      # Jacobi iterations of the step so far, factorisations included
        self.wasted = 0    # those of corrections taken back (their smoothing undone)
        self.cost = 0      # those of the correction pending

    def begin_inplace(self) -> int:
        """Make a correction when one is due; returns the length of the Jacobi run that
        follows (coarse_every, or the wait's worth of iterations up to gem.solver.BLOCK)."""
        every = self.solver.scene.solver.coarse_every
        if self.wait > 0 or self.wasted > WASTE_SHARE * self.work:
            n = min(max(self.wait, 1) * every, BLOCK_MAX)
            self.wait = 0
            self.work += n
            return n
        self.cost = 0
        state, step, law, Minv = self.args
        s = self.solver
        m0 = merit(s, state, step, law, Minv, self.boundary, self.water)
        if self.model is None or self.model.pairs is not state.pairs:
            try:
                self.model = CoarseModel(s, state, step, law, Minv,
                                         s.scene.solver.coarse_damping)
            except RuntimeError:  # SuperLU: the model is singular; the Jacobi release goes on
                self.model = None
                self.wait = self.backoff
                self.backoff = min(2 * self.backoff, WAIT_MAX)
                self.work += every
                return every
            self.factorisations += 1
            self.cost += FACTOR_COST
        self.pending = (_Snapshot(state), m0)
        self.model.correct_inplace(s, state, law, Minv, self.boundary, self.half_skin)
        self.tried += 1
        return every

    def end_inplace(self, status: int) -> bool:
        """After the Jacobi run that followed a correction: True when the correction was
        taken back (the run's iterations are undone too; go on from the restored state)."""
        if self.pending is None:
            return False
        snap, m0 = self.pending
        self.pending = None
        self.cost += int(self.solver.info[K.ITERATIONS])
        self.work += self.cost
        if status == K.CONVERGED:
            self.corrections += 1
            return False
        state, step, law, Minv = self.args
        if status == K.BLOCK_DONE:  # the run's last evaluation is of the current state
            m1 = _merit_of_work_arrays(self.solver, state, step)
        else:                       # it moved after its last evaluation
            m1 = merit(self.solver, state, step, law, Minv, self.boundary, self.water)
        if m1 < m0:
            self.corrections += 1
            self.backoff = max(1, self.backoff // 2)
            return False
        snap.restore_inplace(state)
        self.wasted += self.cost
        fresh = self.model.uses <= 1
        self.model = None  # the next correction builds its model from the current network
        if fresh:  # a new model did not help either: let the Jacobi release work a while
            self.wait = self.backoff
            self.backoff = min(2 * self.backoff, WAIT_MAX)
        return True
