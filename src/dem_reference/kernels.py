"""Explicit DEM kernels (Cundall-Strack), numba on flat float64 arrays.

Leapfrog central differences, as in Cundall and Strack (1979): with positions at t and
velocities at t - dt/2, each time step
1. assembles the resultant force and moment on every grain from the contact forces at t
   (the shared law's elastic forces, plus contact dashpots when damping is viscous) and
   the body force;
2. updates the boundary (the shared wall kernels: the servo correction, and the ramp of a
   strain increment);
3. updates velocities to t + dt/2 (with Cundall's local damping when chosen) and moves
   every grain by v dt, r omega dt;
4. updates every contact force from that motion with the shared per-pair pieces of
   `granular.contact.kernels` (the same incremental tangential law, no tension, Coulomb cap
   and per-contact dissipation bookkeeping as GEM's `move_and_update`) and adds its forces
   to the next step's resultants, in one pass over the pairs.

Sign conventions are those of `granular.contact.kernels`: n from disc i to the contact,
t = (-n_y, n_x); the force on i from a contact is -(p_n n + p_t t) and its moment -r_i p_t;
the force on j is +(p_n n + p_t t) with the moment -r_j p_t.
"""
from collections import namedtuple

import numpy as np
from numba import njit

from granular.contact.law import COHESION, KN, KT, TAN_PHI
from granular.boundary.kernels import WALL_STEP_MAX, boundary_update, strain_move
from granular.contact.kernels import (DISSIP, SLIP, UT, WALL_NX, WALL_NY, contact_class,
                                      cell_affine_move, contact_update, disc_geometry,
                                      outdated, tangential_increment, wall_geometry)

#: slots of the time steps' `info`: steps done, the unbalanced ratio, the kinetic energy
#: [erg], the stress error [dyn/cm], the residual max |F| [dyn], the worst grain, the
#: damping energy [erg], the elastic energy [erg], servo-capped steps, ramp steps left
(STEPS, RATIO, KINETIC, SERR, RESIDUAL, WORST, DAMPING, ELASTIC, CAPPED,
 RAMP_LEFT) = range(10)

CONVERGED = 0
NEEDS_REBUILD = 1
BLOCK_DONE = 2
NOT_FINITE = 3
TOO_FAST = 4

DAMP_NONE, DAMP_LOCAL, DAMP_VISCOUS = 0, 1, 2

# The kernels take their arrays by name: grains, contacts and boundary (granular.arrays),
# and the namedtuples below.

#: the time integration: m (N,) masses [g]; v (N, 2) velocities [cm/s]; om (N,) angular
#: velocities [rad/s]; wall_vel (4,) the walls' velocities [cm/s]; dt the time step [s];
#: local Cundall's local damping factor; visc the viscous ratio of the contact dashpots
#: (0: none)
Motion = namedtuple("Motion", ["m", "v", "om", "wall_vel", "dt", "local", "visc"])

#: a strain increment ramped over time steps: de (2,) the log strain of a time step, centre
#: (2,) the boundary's centre (boundary discs move about it, Eq. 16), left its time steps
#: still to make; F (2, 2) a periodic cell's deformation gradient of a time step (every
#: grain moved with the cell, granular.contact.kernels.cell_affine_move), zeros for none
Ramp = namedtuple("Ramp", ["de", "centre", "left", "F"])

#: the convergence test and the budget of one call: max_steps, check_every, the tolerances
#: (unbalanced ratio, kinetic over elastic energy, stress error [dyn/cm]), and the pair
#: list's validity: x_ref, wall_ref where it was built, half_skin [cm]
Stop = namedtuple("Stop", ["max_steps", "check_every", "unbalanced_tol", "kinetic_tol",
                           "stress_tol", "x_ref", "wall_ref", "half_skin"])

#: work arrays and outputs: F, Fd (N, 3) the resultants and their dashpots' part [dyn];
#: wall_fd, wall_force, wall_k, dwall (4,); nc (N,) int64 contacts a grain; dX (N, 3) the
#: move [cm]; sigma, err (2,); info (10,) (see `run_steps`)
Work = namedtuple("Work", ["F", "Fd", "wall_fd", "wall_force", "wall_k", "nc", "dX",
                           "dwall", "sigma", "err", "info"])


@njit(cache=True, error_model="numpy")
def resultants(g, c, b, mo, dcn, dct, wk, energy, tangential):
    """The resultants at the current positions (returns the elastic energy [erg]):
    `update_and_resultants` after no move (the contact update of a zero move leaves every
    force as it is)."""
    dX = np.zeros((g.x.shape[0], 3))
    return update_and_resultants(g, c, b, mo, dX, g.x, dcn, dct, wk, energy, tangential)[0]


@njit(cache=True, error_model="numpy")
def update_and_resultants(g, c, b, mo, dX, x_ref, dcn, dct, wk, energy, tangential):
    """The grains moved by dX (the walls already moved), then one pass over the pairs:
    each pair's contact update, the same as `granular.contact.kernels.move_and_update`
    (the shared per-pair pieces: du_t, geometry, law and dissipation bookkeeping), then its
    forces added to the resultants. Returns (the contacts' elastic energy [erg], the
    largest squared displacement of a grain from x_ref [cm^2], for `outdated`): the move,
    the clearing of the resultants and the pair list's test are one pass over the grains.

    F[a] = (f_x, f_y, moment / r_a) [dyn], dashpots included; Fd[a]: the dashpots' part of
    it, and wall_fd[k] the dashpots' force on wall k along its axis (for the damping
    energy, taken with mid-step velocities in `integrate`); wall_force[k]: normal force the
    grains push wall k with [dyn]; wall_k[k]: the sum of kn of its contacts [dyn/cm].
    visc = viscous_ratio (0: no dashpots): each touching contact has a
    normal dashpot dcn[c] = 2 visc sqrt(m_eff kn) and, while it sticks, a tangential one
    dct[c] with kt (`dashpot_coefficients`); the total normal force is kept compressive.
    energy = False (a scene without [output] energy): no per-pair bookkeeping (acc, du_t)
    and no dashpot share (Fd, wall_fd), which only the damping energy needs.
    tangential = False (`has_tangential`: no tangential stiffness, no tangential force, no
    energy bookkeeping): no tangential increments and no moments, which are then all zero.
    """
    x, w, r, body = g.x, g.w, g.r, g.body
    pi, pj, n_pairs, nx, ny, delta = c.i, c.j, c.n, c.nx, c.ny, c.delta
    fn, ft, law, acc, du_t = c.fn, c.ft, c.law, c.acc, c.du
    wall_pos, period = b.pos, b.period
    v, om, wall_vel, visc = mo.v, mo.om, mo.wall_vel, mo.visc
    F, Fd, wall_fd, wall_force, wall_k = wk.F, wk.Fd, wk.wall_fd, wk.wall_force, wk.wall_k
    N = F.shape[0]
    dmax2 = 0.0
    for a in range(N):
        xa = x[a, 0] + dX[a, 0]
        ya = x[a, 1] + dX[a, 1]
        x[a, 0] = xa
        x[a, 1] = ya
        w[a] += dX[a, 2] / r[a]
        ddx = xa - x_ref[a, 0]
        ddy = ya - x_ref[a, 1]
        dmax2 = max(dmax2, ddx * ddx + ddy * ddy)
        F[a, 0] = body[a, 0]
        F[a, 1] = body[a, 1]
        F[a, 2] = body[a, 2]
        if energy:
            Fd[a, 0] = 0.0
            Fd[a, 1] = 0.0
            Fd[a, 2] = 0.0
    for k in range(wall_force.shape[0]):
        wall_force[k] = 0.0
        wall_k[k] = 0.0
        wall_fd[k] = 0.0
    elastic = 0.0
    for c in range(n_pairs):
        i = pi[c]
        j = pj[c]
        # the contact update, as granular.contact.kernels.move_and_update: the same shared
        # scalar pieces; only their loads and stores are repeated here, since numba calls
        # a function that takes arrays at about 15 times the cost of inline code
        du = 0.0
        if j < N:
            if tangential:
                du = tangential_increment(dX[i, 0], dX[i, 1], dX[i, 2], dX[j, 0], dX[j, 1],
                                          dX[j, 2], nx[c], ny[c])
            gx, gy, d = disc_geometry(x[i, 0], x[i, 1], x[j, 0], x[j, 1], r[i], r[j],
                                      period[0], period[1], period[2])
            kc = 0
        else:
            if tangential:
                du = tangential_increment(dX[i, 0], dX[i, 1], dX[i, 2], 0.0, 0.0, 0.0,
                                          nx[c], ny[c])
            gx, gy, d = wall_geometry(x[i, 0], x[i, 1], r[i], wall_pos[j - N], j - N)
            kc = 1
        if energy:
            du_t[c] = du
            if delta[c] > 0.0:
                acc[c, UT] += du
        nx[c] = gx
        ny[c] = gy
        delta[c] = d
        pn_, pt_, sl, opening = contact_update(d, du, ft[c], law[kc, KN], law[kc, KT],
                                               law[kc, TAN_PHI], law[kc, COHESION])
        if energy and (sl != 0.0 or opening != 0.0):  # adding zeros changes nothing
            acc[c, DISSIP] += opening
            acc[c, SLIP] += abs(sl)
            acc[c, DISSIP] += abs(pt_) * abs(sl)
        fn[c] = pn_
        ft[c] = pt_
        if d <= 0.0:
            continue
        # its forces on the resultants
        cls = contact_class(j, N)
        kn = law[cls, KN]
        kt = law[cls, KT]
        # the values just stored, from registers: numba cannot tell the arrays apart, so
        # a load after a store is made again (8% of this pass)
        cx = gx
        cy = gy
        tx = -cy
        ty = cx
        pn = pn_
        pt = pt_
        elastic += 0.5 * pn * pn / kn
        if kt > 0.0:
            elastic += 0.5 * pt * pt / kt
        if visc > 0.0:
            # relative velocity of i against j at the contact (approach positive along n)
            if j < N:
                rvx = v[i, 0] - v[j, 0]
                rvy = v[i, 1] - v[j, 1]
            else:
                k = j - N
                rvx = v[i, 0] - wall_vel[k] * abs(WALL_NX[k])
                rvy = v[i, 1] - wall_vel[k] * abs(WALL_NY[k])
            vn = rvx * cx + rvy * cy
            dn = dcn[c] * vn
            if pn + dn < 0.0:
                dn = -pn
            dtg = 0.0
            cap = pn_ * law[cls, TAN_PHI] + law[cls, COHESION]
            if kt > 0.0 and abs(pt_) < cap:
                if j < N:
                    vt = rvx * tx + rvy * ty + r[i] * om[i] + r[j] * om[j]
                else:
                    vt = rvx * tx + rvy * ty + r[i] * om[i]
                dtg = dct[c] * vt
            pn += dn
            pt += dtg
            if energy:
                hx = dn * cx + dtg * tx
                hy = dn * cy + dtg * ty
                Fd[i, 0] -= hx
                Fd[i, 1] -= hy
                Fd[i, 2] -= dtg
                if j < N:
                    Fd[j, 0] += hx
                    Fd[j, 1] += hy
                    Fd[j, 2] -= dtg
                else:
                    k = j - N
                    wall_fd[k] += hx * abs(WALL_NX[k]) + hy * abs(WALL_NY[k])
        gx = pn * cx + pt * tx
        gy = pn * cy + pt * ty
        F[i, 0] -= gx
        F[i, 1] -= gy
        if tangential:
            F[i, 2] -= pt
        if j < N:
            F[j, 0] += gx
            F[j, 1] += gy
            if tangential:
                F[j, 2] -= pt
        else:
            k = j - N
            wall_force[k] += pn_
            wall_k[k] += kn
    return elastic, dmax2


@njit(cache=True, error_model="numpy")
def first_not_finite(F, v, x):
    """The first grain with a resultant, velocity or position not finite, or -1."""
    for a in range(F.shape[0]):
        if not (np.isfinite(F[a, 0]) and np.isfinite(F[a, 1]) and np.isfinite(F[a, 2])
                and np.isfinite(v[a, 0]) and np.isfinite(v[a, 1])
                and np.isfinite(x[a, 0]) and np.isfinite(x[a, 1])):
            return a
    return -1


@njit(cache=True, error_model="numpy")
def has_tangential(law, ft, n_pairs, energy):
    """Whether a run of time steps has tangential work to do: some class has a tangential
    stiffness, some pair a tangential force, or the energy bookkeeping wants the
    tangential increments. Without any of these every p_t stays 0 (the law adds
    kt du_t = 0 to p_t = 0), and so does every moment."""
    if energy or law[0, 1] > 0.0 or law[1, 1] > 0.0:
        return True
    for c in range(n_pairs):
        if ft[c] != 0.0:
            return True
    return False


@njit(cache=True, error_model="numpy")
def dashpot_coefficients(pi, pj, n_pairs, m, law, visc, dcn, dct):
    """Each pair's dashpot coefficients [g/s]: dcn = 2 visc sqrt(m_eff kn) normal, dct the
    same with kt; m_eff = m_i m_j / (m_i + m_j), or m_i against a wall. Made once per pair
    list (a square root and a division a pair, a quarter of a time step's cost when made
    in every step)."""
    N = m.shape[0]
    for c in range(n_pairs):
        i = pi[c]
        j = pj[c]
        cls = contact_class(j, N)
        if j < N:
            meff = m[i] * m[j] / (m[i] + m[j])
        else:
            meff = m[i]
        dcn[c] = 2.0 * visc * np.sqrt(meff * law[cls, KN])
        dct[c] = 2.0 * visc * np.sqrt(meff * law[cls, KT])


@njit(cache=True, error_model="numpy")
def integrate(F, Fd, v, om, r, m, kinematic, fixed, dt, local, dX, energy):
    """Velocities to t + dt/2 and the moves dX = (v dt, r omega dt) [cm]; returns
    (energy the damping took in this step [erg] >= 0, kinetic energy at t + dt/2 [erg]
    (spins without a resisting moment left out),
    largest |dX| / r above a tenth (0 when no grain moved that far: all run_steps needs to
    know), its grain). local = Cundall's coefficient (0: none): each component's
    force is reduced by local |F| against its velocity. The damping forces (local, and the
    dashpots' Fd) do the work f.(v_old + v_new)/2 dt: the leapfrog's work over the step;
    energy = False: not counted (0), and Fd not read. A grain with its rotation `fixed`
    does not turn (its moment is the fixture's)."""
    N = F.shape[0]
    damp = 0.0
    kin = 0.0
    worst = 0.0
    wa = -1
    for a in range(N):
        if kinematic[a]:
            v[a, 0] = 0.0
            v[a, 1] = 0.0
            om[a] = 0.0
            dX[a, 0] = 0.0
            dX[a, 1] = 0.0
            dX[a, 2] = 0.0
            continue
        ma = m[a]
        ra = r[a]
        inertia = 0.5 * ma * ra * ra
        # locals, not array reads after writes: numba cannot tell the arrays apart
        vx = v[a, 0]
        vy = v[a, 1]
        oa = 0.0 if fixed[a] else om[a]
        for k in range(2 if fixed[a] else 3):
            f = F[a, k]
            vel = vx if k == 0 else (vy if k == 1 else oa * ra)
            fdamp = Fd[a, k] if energy else 0.0
            if local > 0.0 and vel != 0.0:
                fl = local * abs(f)
                fl = -fl if vel > 0.0 else fl
                f += fl
                fdamp += fl
            if k == 0:
                vx += dt * f / ma
                new = vx
            elif k == 1:
                vy += dt * f / ma
                new = vy
            else:
                oa += dt * f * ra / inertia
                new = oa * ra
            if energy:
                damp -= fdamp * 0.5 * (vel + new) * dt
        v[a, 0] = vx
        v[a, 1] = vy
        om[a] = oa
        dX[a, 0] = vx * dt
        dX[a, 1] = vy * dt
        dX[a, 2] = oa * ra * dt
        kin += 0.5 * ma * (vx * vx + vy * vy)
        # NOTE: a spin that no contact resists (no contact, or only contacts without
        # Coulomb strength: zero moment) changes no force and is never damped, as
        # Cundall's damping acts on forces; it is left out of the kinetic energy that
        # decides the end of a step (comparisons.suite, case kt_1: a disc spinning on a
        # frictionless wall)
        if F[a, 2] != 0.0 and not fixed[a]:
            kin += 0.5 * inertia * oa * oa
        dx = vx * dt
        dy = vy * dt
        d2 = dx * dx + dy * dy
        # the exact test below for every grain near a tenth of its radius or beyond (the
        # margin covers the rounding of d2 against r^2), or not finite
        if not d2 <= 0.0099 * ra * ra:
            s = np.sqrt(d2) / ra
            if not np.isfinite(s):
                s = np.inf
            if s > worst:
                worst = s
                wa = a
    return damp, kin, worst, wa


@njit(cache=True, error_model="numpy")
def run_steps(g, c, b, mo, ramp, stop, wk, energy, tangential):
    """Up to stop.max_steps time steps of one loading step, on grains `g`, contacts `c` and
    boundary `b` (b.kind the boundary kernel's code), with the time integration `mo`
    (`Motion`), the strain ramp `ramp` (`Ramp`), the test `stop` (`Stop`) and the work
    arrays `wk` (`Work`); returns a status and writes wk.info = (steps done, unbalanced
    ratio, kinetic energy, stress error, residual [dyn], worst grain, damping energy
    [erg], elastic energy [erg], servo-capped steps,
    ramp steps left); energy = False ([output] energy off): no energy bookkeeping, the
    damping energy stays 0; tangential = `has_tangential(law, ft, n_pairs, energy)`.

    The step has converged when the ramp is done and, at a check (every `check_every`
    steps), the mean resultant |F| over the free grains with contacts over the mean normal
    contact force is below unbalanced_tol, the kinetic energy over the elastic energy below
    kinetic_tol and the stress error within stress_tol. TOO_FAST: a grain moved more than a
    tenth of its radius in one step (the integration has blown up); NOT_FINITE likewise.
    """
    x, r, kinematic = g.x, g.r, g.kinematic
    pi, pj, n_pairs, fn, delta, law = c.i, c.j, c.n, c.fn, c.delta, c.law
    boundary, wall_pos, Minv, stress_mode, target = b.kind, b.pos, b.Minv, b.stress_mode, \
        b.target
    wparams, water = b.wparams, b.water
    m, v, om, wall_vel, dt, local, visc = mo.m, mo.v, mo.om, mo.wall_vel, mo.dt, mo.local, \
        mo.visc
    ramp_de, centre, ramp_left = ramp.de, ramp.centre, ramp.left
    max_steps, check_every = stop.max_steps, stop.check_every
    unbalanced_tol, kinetic_tol, stress_tol = stop.unbalanced_tol, stop.kinetic_tol, \
        stop.stress_tol
    wall_ref, half_skin = stop.wall_ref, stop.half_skin
    F, Fd, wall_fd, wall_force, wall_k = wk.F, wk.Fd, wk.wall_fd, wk.wall_force, wk.wall_k
    nc, dX, dwall, sigma, err, info = wk.nc, wk.dX, wk.dwall, wk.sigma, wk.err, wk.info
    ramp_dwall = np.zeros(dwall.shape[0])  # the ramp's share of a time step's wall move
    e_damp = info[DAMPING]
    capped = info[CAPPED]
    dcn = np.zeros(n_pairs)
    dct = np.zeros(n_pairs)
    if visc > 0.0:
        dashpot_coefficients(pi, pj, n_pairs, m, law, visc, dcn, dct)
    elastic = resultants(g, c, b, mo, dcn, dct, wk, energy, tangential)
    for s in range(max_steps):
        serr = boundary_update(boundary, wall_force, wall_k, wall_pos, Minv, stress_mode,
                               target, wparams, water, sigma, err, dwall)
        big = 0.0
        for k in range(dwall.shape[0]):
            big = max(big, abs(dwall[k]))
        if big >= wparams[WALL_STEP_MAX] * (1.0 - 1e-12) and big > 0.0:
            capped += 1
        ramping = ramp_left > 0  # this time step makes a move of the ramp
        damp, kin, fastest, fa = integrate(F, Fd, v, om, r, m, kinematic, g.fixed, dt, local,
                                           dX, energy)
        if ramping:  # the ramp: log strain ramp_de a step, from the current box (the
            # boundary discs' moves after integrate, which holds them)
            for k in range(ramp_dwall.shape[0]):
                ramp_dwall[k] = 0.0
            if ramp.F[0, 0] > 0.0:  # a periodic cell: it and every grain deform now
                cell_affine_move(x, r, c, wall_pos, b.period, ramp.F, energy)
            else:
                strain_move(wall_pos, x, centre, kinematic, ramp_de, dX, ramp_dwall)
                for k in range(dwall.shape[0]):
                    dwall[k] += ramp_dwall[k]
            ramp_left -= 1
        if energy:
            for k in range(dwall.shape[0]):  # the dashpots' reaction on moving walls
                damp -= wall_fd[k] * dwall[k]
        e_damp += damp
        for k in range(dwall.shape[0]):
            wall_vel[k] = dwall[k] / dt
        info[STEPS] = s + 1
        info[KINETIC] = kin
        info[SERR] = serr
        info[DAMPING] = e_damp
        info[ELASTIC] = elastic
        info[CAPPED] = capped
        info[RAMP_LEFT] = ramp_left
        if not (np.isfinite(kin) and np.isfinite(serr) and np.isfinite(elastic)):
            info[WORST] = fa if fa >= 0 else first_not_finite(F, v, x)
            return NOT_FINITE
        if fastest > 0.1:
            info[WORST] = fa
            return TOO_FAST
        if (s + 1) % check_every == 0:  # on the resultants of the positions not yet moved
            ratio, res, worst = unbalance(F, kinematic, g.fixed, nc, pi, pj, fn, delta,
                                          n_pairs)
            info[RATIO] = ratio
            info[RESIDUAL] = res
            info[WORST] = worst
            # NOTE: never at a time step that makes a move of the ramp: its move is not
            # made when the step converges, and the ramp's is part of the increment (it was
            # lost when the check fell on the ramp's last time step)
            if not ramping and ramp_left == 0 and ratio <= unbalanced_tol and \
                    serr <= stress_tol and kin <= kinetic_tol * max(elastic, 1e-300):
                info[STEPS] = s  # this step's move is not made: the state is the one checked
                return CONVERGED
        # the walls move; then one pass over the grains (their move) and one over the
        # pairs: the contact update, then the next step's resultants
        for k in range(dwall.shape[0]):
            wall_pos[k] += dwall[k]
        elastic, dmax2 = update_and_resultants(g, c, b, mo, dX, stop.x_ref, dcn, dct, wk,
                                               energy, tangential)
        if outdated(dmax2, wall_pos, wall_ref, half_skin):
            return NEEDS_REBUILD
    return BLOCK_DONE


@njit(cache=True, error_model="numpy")
def unbalance(F, kinematic, fixed, nc, pi, pj, fn, delta, n_pairs):
    """(mean |F| over free grains with contacts / mean p_n over touching contacts,
    max |F| over free grains [dyn] with F = (f_x, f_y, moment / r), a held rotation's
    moment left out, its grain). nc: a work
    array, the contacts of each grain (counted here, as only this test needs them)."""
    N = F.shape[0]
    for a in range(N):
        nc[a] = 0
    for c in range(n_pairs):
        if delta[c] > 0.0:
            nc[pi[c]] += 1
            if pj[c] < N:
                nc[pj[c]] += 1
    fsum = 0.0
    nf = 0
    res = 0.0
    worst = 0
    for a in range(N):
        if kinematic[a]:
            continue
        f2 = F[a, 0] * F[a, 0] + F[a, 1] * F[a, 1]
        if not fixed[a]:  # a held rotation's moment is the fixture's
            f2 += F[a, 2] * F[a, 2]
        f = np.sqrt(f2)
        if f > res:
            res = f
            worst = a
        if nc[a] > 0:
            fsum += np.sqrt(F[a, 0] * F[a, 0] + F[a, 1] * F[a, 1])
            nf += 1
    csum = 0.0
    ncon = 0
    for c in range(n_pairs):
        if delta[c] > 0.0:
            csum += fn[c]
            ncon += 1
    if ncon == 0 or nf == 0:
        return (0.0 if res == 0.0 else np.inf), res, worst
    return (fsum / nf) / (csum / ncon), res, worst
