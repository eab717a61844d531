"""Boundary-control kernels shared by GEM and the DEM reference (numba, flat arrays).

Boundary control works in "modes": z = M eps, with eps = (eps_x, eps_y) the axis strains
(compression positive) and s = M^-T sigma the conjugate stresses, so that s.dz = sigma.deps.
M = I gives the axes; M = [[1, 1], [-1, 1]] gives (eps_v, gamma) with conjugates
(p, q) = ((sx + sy) / 2, (sy - sx) / 2). Each mode is strain- or stress-controlled.

Every update here returns wall displacements `dwall` for one correction: GEM applies one
per Jacobi iteration (relaxation wall_alpha), the DEM one per time step as a servo (gain
servo_gain). The stiffness in the correction is the boundary's own contact stiffness, plus
the pore water's Kw / n in undrained steps, so neither overshoots at Kw = 1e10.
"""
import numpy as np
from numba import njit

#: slots of `wparams`: the relaxation of a wall correction, the walls' largest travel in one
#: correction [cm], kn of a wall contact [dyn/cm]
WALL_ALPHA, WALL_STEP_MAX, WALL_KN = range(3)
#: slots of `water` (a state's pore water, zeros when drained): Kw [dyn/cm^2], the solids'
#: area A_solid [cm^2], the reference pore volume V_ref [cm^2], the pore pressure u
#: [dyn/cm^2]
KW, A_SOLID, V_REF, U = range(4)


@njit(cache=True, error_model="numpy")
def boundary_stresses(wall_force, wall_pos, sigma):
    """Axis stresses of the four-wall box from the wall forces [dyn/cm], compression positive.

    sigma_x = (F_left + F_right) / (2 H), sigma_y = (F_bottom + F_top) / (2 W): Eq. 19 with the
    origin at the box centre, for walls that carry normal forces only.
    """
    W = wall_pos[1] - wall_pos[0]
    H = wall_pos[3] - wall_pos[2]
    sigma[0] = 0.5 * (wall_force[0] + wall_force[1]) / H
    sigma[1] = 0.5 * (wall_force[2] + wall_force[3]) / W


@njit(cache=True, error_model="numpy")
def wall_axis_stiffness(wall_k, wall_pos, kmin):
    """(D_x, D_y): axis stiffness of the symmetric wall pairs [dyn/cm per unit strain].

    A pair moved inwards by h each changes its mean force by (K_1 + K_2) h / 2, with K the
    sum of kn over a wall's contacts; with eps = 2 h / L_across the axis stiffness is
    D = (K_1 + K_2) L_along / (4 L_across). A pair without contacts counts one kn.
    NOTE: the paper's "contact stiffness matrix of boundary" is read as this D, built from
    the kn of the walls' own contacts.
    """
    W = wall_pos[1] - wall_pos[0]
    H = wall_pos[3] - wall_pos[2]
    Dx = max(wall_k[0] + wall_k[1], kmin) * W / (4.0 * H)
    Dy = max(wall_k[2] + wall_k[3], kmin) * H / (4.0 * W)
    return Dx, Dy


@njit(cache=True, error_model="numpy")
def mode_update(sigma, Dxx, Dxy, Dyy, wall_pos, Minv, stress_mode, target, wparams, err,
                dwall):
    """Wall displacements that move the stress-controlled modes towards their targets.

    sigma: (2,) axis stresses the targets refer to [dyn/cm]; D: symmetric 2x2 axis stiffness
    [dyn/cm]. In mode space D_m = M^-T D M^-1; the stress-controlled modes solve
    D_m[f, f] dz_f = wall_alpha * err_f with the strain-controlled dz held at zero, a 2x2
    Newton step when both modes are stress-controlled. The step is capped by scaling both
    components together, so its direction is kept (NOTES.md). Writes err = target - s (zero
    for strain-controlled modes) and dwall (positive = along +x or +y); returns the largest
    |err| [dyn/cm].
    """
    W = wall_pos[1] - wall_pos[0]
    H = wall_pos[3] - wall_pos[2]
    s0 = Minv[0, 0] * sigma[0] + Minv[1, 0] * sigma[1]  # s = M^-T sigma
    s1 = Minv[0, 1] * sigma[0] + Minv[1, 1] * sigma[1]
    worst = 0.0
    err[0] = 0.0
    err[1] = 0.0
    if stress_mode[0]:
        err[0] = target[0] - s0
        worst = max(worst, abs(err[0]))
    if stress_mode[1]:
        err[1] = target[1] - s1
        worst = max(worst, abs(err[1]))
    # D_m = Minv^T D Minv
    a00 = Dxx * Minv[0, 0] + Dxy * Minv[1, 0]
    a01 = Dxx * Minv[0, 1] + Dxy * Minv[1, 1]
    a10 = Dxy * Minv[0, 0] + Dyy * Minv[1, 0]
    a11 = Dxy * Minv[0, 1] + Dyy * Minv[1, 1]
    d00 = Minv[0, 0] * a00 + Minv[1, 0] * a10
    d01 = Minv[0, 0] * a01 + Minv[1, 0] * a11
    d11 = Minv[0, 1] * a01 + Minv[1, 1] * a11
    wa = wparams[WALL_ALPHA]
    z0 = 0.0
    z1 = 0.0
    if stress_mode[0] and stress_mode[1]:
        det = d00 * d11 - d01 * d01
        z0 = wa * (d11 * err[0] - d01 * err[1]) / det
        z1 = wa * (-d01 * err[0] + d00 * err[1]) / det
    elif stress_mode[0]:
        z0 = wa * err[0] / d00
    elif stress_mode[1]:
        z1 = wa * err[1] / d11
    dex = Minv[0, 0] * z0 + Minv[0, 1] * z1
    dey = Minv[1, 0] * z0 + Minv[1, 1] * z1
    big = max(abs(0.5 * dex * W), abs(0.5 * dey * H))
    if big > wparams[WALL_STEP_MAX]:
        dex *= wparams[WALL_STEP_MAX] / big
        dey *= wparams[WALL_STEP_MAX] / big
    log_strain_moves(wall_pos, dex, dey, dwall)
    return worst


@njit(cache=True, error_model="numpy")
def log_strain_moves(wall_pos, dex, dey, dwall):
    """Wall displacements `dwall` (positive = along +x or +y) of the axis strain increments
    (dex, dey), compression positive, as logarithmic strains: each wall of a pair travels
    inwards by L_across (1 - exp(-de)) / 2, so a constant-volume move (dex = -dey) keeps
    W H exactly."""
    W = wall_pos[1] - wall_pos[0]
    H = wall_pos[3] - wall_pos[2]
    hx = 0.5 * W * (1.0 - np.exp(-dex))
    hy = 0.5 * H * (1.0 - np.exp(-dey))
    dwall[0] = hx
    dwall[1] = -hx
    dwall[2] = hy
    dwall[3] = -hy


@njit(cache=True, error_model="numpy")
def strain_move(wall_pos, x, centre, moving, de, dX, dwall):
    """The boundary motion of the axis strain increments de = (de_x, de_y) (logarithmic,
    compression positive), the one that GEM (at a step's start), the DEM (over its ramp,
    a share each time step) and pymunk make: the walls' displacements `dwall` as
    `log_strain_moves`, and the moves dX (N, 3) of the grains flagged `moving` by Eq. 16
    about the boundary's centre, dx = -(1 - exp(-de_x)) (x - x_c) (rotations kept); the
    other rows of dX are left as they are."""
    log_strain_moves(wall_pos, de[0], de[1], dwall)
    fx = 1.0 - np.exp(-de[0])
    fy = 1.0 - np.exp(-de[1])
    for a in range(x.shape[0]):
        if moving[a]:
            dX[a, 0] = -fx * (x[a, 0] - centre[0])
            dX[a, 1] = -fy * (x[a, 1] - centre[1])
            dX[a, 2] = 0.0


# The boundary updates share one signature, (wall_force, wall_k, wall_pos, Minv,
# stress_mode, target, wparams, water, sigma, err, dwall) -> largest stress error [dyn/cm];
# the orchestrator picks one by its code (HOLD, WALLS, WALLS_UNDRAINED) for `iterate`.
HOLD, WALLS, WALLS_UNDRAINED = 0, 1, 2

@njit(cache=True, error_model="numpy")
def boundary_hold(wall_force, wall_k, wall_pos, Minv, stress_mode, target, wparams, water,
                  sigma, err, dwall):
    """No boundary update: boundary discs stay where the step's increment put them."""
    for k in range(dwall.shape[0]):
        dwall[k] = 0.0
    return 0.0


@njit(cache=True, error_model="numpy")
def boundary_step(wall_force, wall_k, wall_pos, Minv, stress_mode, target, wparams, water,
                  sigma, err, dwall):
    """Stress control of a dry specimen: the walls move by the boundary's own contact
    stiffness. wparams = (wall_alpha, wall_step_max [cm], kn_wall [dyn/cm]); `water` is
    not used."""
    boundary_stresses(wall_force, wall_pos, sigma)
    Dx, Dy = wall_axis_stiffness(wall_k, wall_pos, wparams[WALL_KN])
    return mode_update(sigma, Dx, 0.0, Dy, wall_pos, Minv, stress_mode, target, wparams, err,
                       dwall)


@njit(cache=True, error_model="numpy")
def pore_pressure(wall_pos, water):
    """Undrained pore pressure u = Kw ln(V_ref / V) [dyn/cm^2], the integral of
    du = -Kw dV / V_void (no seepage) over the void area V = W H - A_solid [cm^2].

    water = (Kw [dyn/cm^2], A_solid [cm^2], V_ref [cm^2] the void area where u = 0).
    """
    V = (wall_pos[1] - wall_pos[0]) * (wall_pos[3] - wall_pos[2]) - water[A_SOLID]
    return water[KW] * np.log(water[V_REF] / V), V


@njit(cache=True, error_model="numpy")
def water_stiffness(Kw, A, V):
    """The pore water's stiffness against a volumetric strain, Kw / n [dyn/cm^2]: n = V / A
    the porosity (V the void area, A the specimen's), du = (Kw / n) deps_v. The one home of
    this formula: the wall update below and GEM's global corrections (gem.twolevel)."""
    return Kw * A / V


@njit(cache=True, error_model="numpy")
def boundary_step_undrained(wall_force, wall_k, wall_pos, Minv, stress_mode, target, wparams,
                            water, sigma, err, dwall):
    """Stress control of an undrained specimen: targets are TOTAL stresses, effective stress
    from the walls plus the pore pressure u (both axes); the water's stiffness Kw / n
    (n the porosity) couples both axes, dsigma_x = dsigma_y = du = (Kw / n) deps_v, and enters
    the 2x2 update in both rows (NOTES.md: ignoring it overshoots by far). Writes u into
    water[U]."""
    boundary_stresses(wall_force, wall_pos, sigma)
    u, V = pore_pressure(wall_pos, water)
    water[U] = u
    Dx, Dy = wall_axis_stiffness(wall_k, wall_pos, wparams[WALL_KN])
    A = (wall_pos[1] - wall_pos[0]) * (wall_pos[3] - wall_pos[2])
    Kn = water_stiffness(water[KW], A, V)
    sigma[0] += u
    sigma[1] += u
    return mode_update(sigma, Dx + Kn, Kn, Dy + Kn, wall_pos, Minv, stress_mode, target,
                       wparams, err, dwall)


@njit(cache=True, error_model="numpy")
def boundary_update(kind, wall_force, wall_k, wall_pos, Minv, stress_mode, target, wparams,
                    water, sigma, err, dwall):
    """The boundary kernel the orchestrator chose for this step (`kind`).

    NOTE: numba's cache does not keep functions that take other jitted functions as
    arguments across processes (each process recompiles them), so the choice is an integer
    code and this is the only place that branches on it.
    """
    if kind == WALLS:
        return boundary_step(wall_force, wall_k, wall_pos, Minv, stress_mode, target, wparams,
                             water, sigma, err, dwall)
    if kind == WALLS_UNDRAINED:
        return boundary_step_undrained(wall_force, wall_k, wall_pos, Minv, stress_mode,
                                       target, wparams, water, sigma, err, dwall)
    return boundary_hold(wall_force, wall_k, wall_pos, Minv, stress_mode, target, wparams,
                         water, sigma, err, dwall)
