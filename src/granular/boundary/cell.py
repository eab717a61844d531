"""Stress control of a periodic cell, shared by every solver that relaxes grains in one.

A periodic cell has no walls whose forces a servo could read within the iterations: its
stress is the contacts' (Love-Weber), a sum over every contact. So the cell's
stress-controlled modes are met between relaxations: the solver relaxes the grains with
the cell held, `CellControl.error` measures the relaxed state's mode stresses against the
step's targets, and while an error exceeds solver.stress_tol, `CellControl.correction`
gives the next strain increment of the cell, which the solver applies as it applies a
strain step (every grain moved with the cell), and relaxes again.

The correction is a Newton step on the relaxed response, ds = D_m dz in the step's modes
(z = M eps, s = M^-T sigma, granular.protocols), with D the affine (Voigt) stiffness of
the current contacts, an upper bound of the relaxed one (so that a step falls short of the
target rather than past it), divided by how much softer the last correction's observed
response was than D predicted (a secant factor, 1 to SOFT_MAX), so that a few relaxations
meet the target. (Broyden's rank-one update of D was tried first: on a loose packing, whose
response is nil until the grains touch, it drove the cell the wrong way.) An undrained step's
targets are total stresses: the pore pressure u = Kw ln(V_ref / V) of the cell's void
area joins both axes, with its stiffness Kw / n (granular.boundary.kernels), as for walls.
A correction is capped at CELL_STEP_MAX of strain in either axis (a loose packing has
almost no stiffness), keeping its direction.

NOTE: departure from a servo within the iterations (the walls' way, and YADE's
`PeriodicCellDriver`): the cell moves only between relaxed states, which costs a
relaxation per correction but makes each correction an exact measurement of the response.
"""
from __future__ import annotations

import numpy as np

from granular.analysis import contact_stress
from granular.boundary.kernels import A_SOLID, KW, U, pore_pressure, water_stiffness
from granular.contact.law import DISC_DISC, KN, KT
from granular.protocols import STAGE_KINDS

#: largest strain of a correction in either axis [-]
CELL_STEP_MAX = 5e-3
#: largest factor by which the relaxed response is taken to be softer than the affine [-]
SOFT_MAX = 100.0
#: corrections of one loading step after which its solver gives up (a relaxation that needs
#: no iteration, as a lattice's, would otherwise never reach the iteration cap)
MAX_CORRECTIONS = 1000


class CellControl:
    """The stress-controlled modes of one loading step in a periodic cell.

    Three modes: the step's two (z = M eps, s = M^-T sigma over the axes) and the cell's
    shear gamma_xy, whose stress is tau = -sigma_xy (the shear stress that resists a
    positive gamma_xy; sigma is compression positive). step: the LoadStep (M,
    stress_mode, target, undrained, shear_stress_mode, shear_target); law: the step's law
    table. `applied` (3,) sums the corrections (de_x, de_y, d gamma_xy), which the solver
    adds to the step's strain; `corrections` counts them.
    """

    def __init__(self, state, step, law):
        self.M = np.eye(3)
        self.M[:2, :2] = step.M
        self.Minv = np.linalg.inv(self.M)
        # NOTE: a stage that says nothing of the cell's shear (all but "strain", which holds
        # it, and "simple_shear") holds its shear stress at zero, as frictionless walls do:
        # an isotropic consolidation held at gamma_xy left tau = 0.15 sigma_0 on 100 discs
        kind = STAGE_KINDS[step.kind]
        free = not kind.strain and not kind.cell_shear
        self.mode = np.append(np.asarray(step.stress_mode, bool),
                              bool(step.shear_stress_mode) or free)
        self.target = np.append(np.asarray(step.target, float), float(step.shear_target))
        self.undrained = bool(step.undrained)
        self.law = law
        self.applied = np.zeros(3)
        self.corrections = 0
        self._soft = 1.0    # the relaxed response's softness against the affine one
        self._last = None   # (dz, s, the response D predicted) of the correction before
        self._s = None      # the mode stresses `error` measured last

    @classmethod
    def of(cls, state, step, law) -> "CellControl | None":
        """The control of a loading step's periodic cell, or None when the state has no
        cell or the step no stress-controlled mode of it (all its modes strain-controlled:
        the solver applies the increment and relaxes, and is done)."""
        if not state.cell:
            return None
        control = cls(state, step, law)
        return control if control.mode.any() else None

    @property
    def exhausted(self) -> bool:
        """The step has made MAX_CORRECTIONS corrections: its solver must give up."""
        return self.corrections >= MAX_CORRECTIONS

    def stresses(self, state) -> np.ndarray:
        """(3,) (sigma_x, sigma_y, tau) the targets refer to [dyn/cm]: the contact stress,
        plus the pore pressure on both axes when undrained (written into state.water[U])."""
        c = contact_stress(state)
        sig = np.array([c[0], c[1], -c[2]])
        if self.undrained:
            u, _ = pore_pressure(state.wall_pos, state.water)
            state.water[U] = u
            sig[:2] += u
        return sig

    def error(self, state) -> tuple[np.ndarray, float]:
        """(target - s over the stress-controlled modes, zero elsewhere; the largest
        |error| [dyn/cm])."""
        s = self._s = self.Minv.T @ self.stresses(state)
        err = np.where(self.mode, self.target - s, 0.0)
        return err, float(np.max(np.abs(err)))

    def correction(self, state, err: np.ndarray) -> tuple[np.ndarray, float]:
        """The next increment of the cell from the state `error` measured last, and its
        error `err`: ((2,) log strains de_x, de_y, compression positive; d gamma_xy),
        counted in `applied`."""
        f = np.flatnonzero(self.mode)
        s = self._s
        D = self._affine(state)[np.ix_(f, f)]
        if self._last is not None:  # how much softer the relaxed response was than D's
            dz0, s0, pred = self._last
            obs = (s - s0)[f]
            if float(obs @ pred) > 0.0:
                self._soft = float(np.clip((pred @ pred) / (obs @ pred), 1.0, SOFT_MAX))
        dz = np.zeros(3)
        dz[f] = self._soft * np.linalg.solve(D, err[f])
        de = self.Minv @ dz
        big = float(np.max(np.abs(de)))
        if big > CELL_STEP_MAX:
            de *= CELL_STEP_MAX / big
            dz = self.M @ de
        self._last = (dz, s, D @ dz[f])
        self.applied += de
        self.corrections += 1
        return de[:2], float(de[2])

    def _affine(self, state) -> np.ndarray:
        """D_m = M^-T D M^-1 from the affine (Voigt) stiffness of the touching contacts over
        (eps_x, eps_y, gamma_xy) against (sigma_x, sigma_y, tau): a strain component b moves
        a contact's ends apart by G_b l (G_x = -e_x e_x, G_y = -e_y e_y, G_gamma = e_x e_y),
        so d p_n = -kn n.G_b l, d p_t = -kt t.G_b l, and d sigma_a = (1/A) sum (d p_n n +
        d p_t t) . P_a l with P_a the stress component's projection; plus Kw / n on the axes
        when undrained [dyn/cm]."""
        p = state.pairs
        act = np.flatnonzero(p.delta[:p.n] > 0.0)
        nx, ny = p.nx[act], p.ny[act]
        i, j = p.i[act], p.j[act]
        length = state.r[i] + state.r[j] - p.delta[act]
        lx, ly = nx * length, ny * length
        tx, ty = -ny, nx
        kn, kt = self.law[DISC_DISC, KN], self.law[DISC_DISC, KT]

        def parts(vx, vy):  # v . G_b l for b = x, y, gamma
            return np.array([-vx * lx, -vy * ly, vx * ly])

        def proj(gx, gy):   # (sigma_x, sigma_y, tau) of a unit force g per contact
            return np.array([gx * lx, gy * ly, -0.5 * (gx * ly + gy * lx)])
        A = state.area()
        D = (kn * proj(nx, ny) @ parts(nx, ny).T + kt * proj(tx, ty) @ parts(tx, ty).T) / -A
        if self.undrained:
            V = A - state.water[A_SOLID]
            D[:2, :2] += water_stiffness(state.water[KW], A, V)
        D += 1e-12 * max(float(np.trace(D)), 1.0) * np.eye(3)  # never singular
        return self.Minv.T @ D @ self.Minv
