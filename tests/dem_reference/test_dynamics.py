"""Dynamics against closed forms (issue 21, part 5): the `motion` stage and a scene's
initial velocities, run end to end, and the DEM's collisions under each damping law.

Closed forms, derived here:
1. Free flight: a disc with no contact and velocity v moves v T in a time T and keeps its
   spin; under a weight per area w along d it falls as x0 + v T + g d T^2 / 2 with
   g = w / density (leapfrog: to O(dt / T)).
2. A disc launched at v0 without spin on a rough floor (friction mu = tan phi_w) under
   gravity g slides while friction mu m g slows it and spins it up: v = v0 - mu g t,
   r omega = -2 mu g t (I = m r^2 / 2), until v = -r omega at t_s = v0 / (3 mu g). Its
   angular momentum about the floor point below its centre is conserved (friction and
   the floor's normal force act there, and the weight's line passes through it), so it
   then rolls at v = v0 / (1 + I / (m r^2)) = 2 v0 / 3; the tangential spring's
   oscillation after the slip (sqrt(3 kt / m)) leaves that as the mean speed.
3. A head-on collision of two equal discs (m_eff = m / 2, omega0 = sqrt(kn / m_eff)),
   approaching at v each, in their centre-of-mass frame:
   - no damping: restitution e = 1, contact time pi / omega0;
   - Cundall's local damping alpha: each disc's force is (1 + alpha) kn delta while it
     approaches and (1 - alpha) kn delta while it recedes (the force against the velocity
     is raised, with it lowered), two half oscillations: e = sqrt((1 - alpha) /
     (1 + alpha)), contact time pi / 2 (1 / omega+ + 1 / omega-),
     omega+- = omega0 sqrt(1 +- alpha). NOTE: local damping acts on each disc's velocity
     in the lab frame, so this holds in the centre-of-mass frame only;
   - a viscous dashpot c = 2 zeta sqrt(m_eff kn) with the total force kept compressive:
     delta = v_rel / omega_d exp(-zeta omega0 t) sin(omega_d t) until the force
     kn delta + c delta' reaches zero at t_F (found by bisection on that closed form);
     the discs then fly apart at delta'(t_F): e = -delta'(t_F) / v_rel, and the overlap
     ends at t_F + delta(t_F) / -delta'(t_F) (Schwager and Poeschel 2007 on this model).
"""
import math

import numpy as np
import pytest

from gemlab import api
from granular.runfile import open_run

R, RHO, KN, KT = 0.5, 2.53, 1e8, 7e7
M = RHO * math.pi * R * R


def write_case(tmp_path, x, stage, solver="dem", parts="", body="", phi_w=25.0,
               box=(0.0, 6.0, 0.0, 4.0), settings=""):
    csv = tmp_path / "discs.csv"
    csv.write_text(f"# box: {box[0]} {box[1]} {box[2]} {box[3]}\nx,y,r\n" +
                   "".join(f"{a!r},{b!r},{R}\n" for a, b in x))
    own = settings or ("[dem]\ndamping = \"none\"\n" if solver == "dem" else
                       "[pymunk]\ndamping = 1.0\ndt = 2e-5\n")
    p = tmp_path / "scene.toml"
    p.write_text(f"""
[scene]
name = "dynamics"
[specimen]
packing = "discs.csv"
[materials]
disc_disc = {{ kn = {KN}, kt = {KT}, friction_deg = 25.0 }}
disc_wall = {{ kn = {KN}, kt = {KT}, friction_deg = {phi_w} }}
density = {RHO}
{body}
{parts}
{stage}
[solver]
name = "{solver}"
{own}
""")
    return p


def history(h5):
    """(times at each recorded step's end [s], x (K, N, 2), v (K, N, 2), om (K, N))."""
    with open_run(h5) as rf:
        steps = [rf.step(k) for k in range(rf.n_steps)]
    t = np.cumsum([float(s["scalars"]["time"]) for s in steps])
    g = [s["grains"] for s in steps]
    return (t, np.array([a["x"] for a in g]), np.array([a["v"] for a in g]),
            np.array([a["om"] for a in g]))


def motion(duration, steps):
    return f"[[stages]]\nkind = \"motion\"\nduration = {duration}\nsteps = {steps}\n"


# ------------------------------------------------------------------------ 1. free flight
@pytest.mark.parametrize("solver", ["dem", "pymunk"])
def test_a_launched_disc_flies_free_and_keeps_its_spin(tmp_path, solver):
    v, om, T = (12.0, -7.0), 3.0, 0.05
    p = write_case(tmp_path, [(2.0, 2.0)], motion(T, 5), solver=solver,
                   parts=f"[[discs]]\nids = [0]\nvelocity = [{v[0]}, {v[1]}]\nomega = {om}\n")
    t, x, vel, spin = history(api.run(p, tmp_path / "run.h5", progress=False))
    assert t[-1] == pytest.approx(T, rel=1e-12)  # the stage lasts its duration exactly
    assert np.allclose(x[:, 0], np.array([2.0, 2.0]) + np.outer(t, v), rtol=0, atol=1e-9)
    assert np.allclose(vel[:, 0], v, rtol=0, atol=1e-9)
    assert np.allclose(spin[:, 0], om, rtol=1e-12)


@pytest.mark.parametrize("solver", ["dem", "pymunk"])
def test_a_disc_falls_along_a_tilted_weight(tmp_path, solver):
    w, d, T = 2.0e3, (0.6, -0.8), 0.02
    g = w / RHO
    p = write_case(tmp_path, [(2.0, 2.5)], motion(T, 4), solver=solver,
                   body=f"[body_force]\nweight_per_area = {w}\ndirection = [3.0, -4.0]\n")
    t, x, _, _ = history(api.run(p, tmp_path / "run.h5", progress=False))
    want = np.array([2.0, 2.5]) + 0.5 * g * np.outer(t ** 2, d)
    drop = 0.5 * g * T * T
    assert np.max(np.abs(x[:, 0] - want)) < 0.01 * drop


def test_velocities_from_the_packing_file_fly_and_a_table_replaces_them(tmp_path):
    """The packing's vx, vy, omega columns set each disc out; a [[discs]] table given for
    the second disc replaces the file's velocity of that disc."""
    T = 0.02
    p = write_case(tmp_path, [], motion(T, 2),
                   parts="[[discs]]\nids = [1]\nvelocity = [0.0, 4.0]\n")
    (tmp_path / "discs.csv").write_text("# box: 0.0 6.0 0.0 4.0\nx,y,r,vx,vy,omega\n"
                                        "1.5,2.0,0.5,3.0,-1.0,7.0\n4.0,2.0,0.5,-2.0,0.0,-1.0\n")
    t, x, v, om = history(api.run(p, tmp_path / "run.h5", progress=False))
    assert np.allclose(x[-1], [[1.5 + 3.0 * T, 2.0 - 1.0 * T], [4.0, 2.0 + 4.0 * T]],
                       rtol=0, atol=1e-9)
    assert np.allclose(om[-1], [7.0, -1.0], rtol=1e-12)


def test_gem_refuses_velocities_of_the_packing_file_in_one_line(tmp_path):
    from conftest import gemlab_here
    p = write_case(tmp_path, [], motion(0.01, 1))
    (tmp_path / "discs.csv").write_text("# box: 0.0 6.0 0.0 4.0\nx,y,r,omega\n2.0,2.0,0.5,1.0\n")
    text = p.read_text().replace("[[stages]]\nkind = \"motion\"\nduration = 0.01\nsteps = 1",
                                 "[[stages]]\nkind = \"strain\"\nsteps = 1")
    p.write_text(text)
    r = gemlab_here("run", p, "--out", tmp_path / "run.h5", "--solver", "gem")
    assert r.returncode == 2, r.stderr
    assert "the file gives velocities" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run.h5").exists()


def test_gem_refuses_the_launched_disc_in_one_line(tmp_path):
    from conftest import gemlab_here
    p = write_case(tmp_path, [(2.0, 2.0)], motion(0.01, 1),
                   parts="[[discs]]\nids = [0]\nvelocity = [1.0, 0.0]\n")
    r = gemlab_here("run", p, "--out", tmp_path / "run.h5", "--solver", "gem")
    assert r.returncode == 2
    assert "quasi-static" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run.h5").exists()


# ------------------------------------------------------------ 2. rolling on a rough floor
PHI_W = 25.0
G = 981.0


def rolling(tmp_path, solver, v0=10.0):
    mu = math.tan(math.radians(PHI_W))
    ts = v0 / (3 * mu * G)
    y = R - M * G / KN   # set down at its settlement under its weight
    p = write_case(tmp_path, [(1.0, y)], motion(2.0 * ts, 200), solver=solver,
                   parts=f"[[discs]]\nids = [0]\nvelocity = [{v0}, 0.0]\n",
                   body=f"[body_force]\nweight_per_area = {RHO * G!r}\n", phi_w=PHI_W)
    return history(api.run(p, tmp_path / "run.h5", progress=False)), mu, ts


@pytest.mark.parametrize("solver", ["dem", "pymunk"])
def test_a_disc_launched_on_a_rough_floor_slides_then_rolls_at_two_thirds(tmp_path, solver):
    v0 = 10.0
    (t, x, v, om), mu, ts = rolling(tmp_path, solver, v0)
    vx, slip = v[:, 0, 0], v[:, 0, 0] + R * om[:, 0]
    sliding = t < 0.8 * ts
    # while it slides: decelerated by mu g, spun up by 2 mu g (friction starts one time
    # step late in both solvers, the DEM's tangential spring loading from its first move:
    # up to mu g dt and 2 mu g dt behind, dt at most 3e-5 s here)
    lag = mu * G * 3e-5
    assert np.allclose(vx[sliding], v0 - mu * G * t[sliding], rtol=0, atol=1e-3 * v0 + lag)
    assert np.allclose(-R * om[sliding, 0], 2 * mu * G * t[sliding], rtol=0,
                       atol=1e-3 * v0 + 2 * lag)
    # the slip ends at t_s ...
    k = int(np.flatnonzero(slip <= 0.0)[0])
    t_end = t[k - 1] + (t[k] - t[k - 1]) * slip[k - 1] / (slip[k - 1] - slip[k])
    assert t_end == pytest.approx(ts, rel=0.01)
    # ... and it rolls on at 2 v0 / 3 (the mean over the tangential spring's oscillation)
    assert vx[t > 1.3 * ts].mean() == pytest.approx(2 * v0 / 3, rel=2e-3)


# ---------------------------------------------------------------- 3. head-on collisions
def collide(damping, value, v=5.0, gap=2e-3, safety=0.005):
    """Two equal discs approaching at v each: (restitution, contact time [s]) measured
    time step by time step, the overlap's zero crossings interpolated linearly (the discs
    fly at constant speed on either side of the contact)."""
    from conftest import make
    from dem_reference.solver import DEMSolver
    key = {"local": "local_damping", "viscous": "viscous_ratio"}.get(damping)
    dem = f"[dem]\ndamping = \"{damping}\"\nsafety = {safety}\n" + \
        (f"{key} = {value}\n" if key else "")
    x = [[2.0 - R - gap / 2, 2.0], [2.0 + R + gap / 2, 2.0]]
    scene, st = make("[[stages]]\nkind = \"motion\"\nduration = 1.0\n", x, [R, R],
                     box=(0.0, 4.0, 0.0, 4.0), solver="name = \"dem\"",
                     extra=f"density = {RHO}\n{dem}\n[[discs]]\nids = [0]\nvelocity = "
                           f"[{v}, 0.0]\n[[discs]]\nids = [1]\nvelocity = [{-v}, 0.0]\n")
    sol = DEMSolver(scene, st)
    dt = sol.dt
    overlap, vrel = [], []
    n = int(3 * gap / (2 * v) / dt + 20 * math.pi * math.sqrt(M / 2 / KN) / dt)
    for _ in range(n):
        sol.advance_inplace(st, 1)
        overlap.append(2 * R - np.linalg.norm(st.x[1] - st.x[0]))
        vrel.append(st.v[0, 0] - st.v[1, 0])
    d = np.array(overlap)
    tt = dt * np.arange(1, n + 1)
    on = np.flatnonzero(d > 0.0)
    assert on.size and on[-1] < n - 10 and np.all(np.diff(on) == 1)  # one contact, ended

    def cross(k):  # time where d crosses zero between steps k and k + 1
        return tt[k] + dt * d[k] / (d[k] - d[k + 1])
    t_c = cross(on[-1]) - cross(on[0] - 1)
    e = -vrel[-1] / (2 * v)
    return e, t_c, dt


def viscous_exact(zeta, v_rel=1.0):
    w0 = math.sqrt(KN / (M / 2))
    wd = w0 * math.sqrt(1 - zeta * zeta)

    def delta(t):
        return v_rel / wd * math.exp(-zeta * w0 * t) * math.sin(wd * t)

    def rate(t):
        return v_rel * math.exp(-zeta * w0 * t) * (math.cos(wd * t) -
                                                   zeta * w0 / wd * math.sin(wd * t))

    def force(t):  # over m_eff: w0^2 delta + 2 zeta w0 delta'
        return w0 * w0 * delta(t) + 2 * zeta * w0 * rate(t)
    lo, hi = 0.5 * math.pi / wd, math.pi / wd   # past the deepest point, force > 0 ... < 0
    assert force(lo) > 0 > force(hi)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if force(mid) > 0 else (lo, mid)
    tF = 0.5 * (lo + hi)
    return -rate(tF) / v_rel, tF + delta(tF) / -rate(tF)


@pytest.mark.parametrize("damping, value", [("none", 0.0), ("local", 0.3), ("local", 0.7),
                                            ("viscous", 0.1), ("viscous", 0.5)])
def test_head_on_collision_restitution_and_contact_time(damping, value):
    w0 = math.sqrt(KN / (M / 2))
    if damping == "none":
        e_want, t_want = 1.0, math.pi / w0
    elif damping == "local":
        wp, wm = w0 * math.sqrt(1 + value), w0 * math.sqrt(1 - value)
        e_want, t_want = math.sqrt((1 - value) / (1 + value)), 0.5 * math.pi * (1 / wp + 1 / wm)
    else:
        e_want, t_want = viscous_exact(value)
    # the leapfrog is first order at the contact's ends and where the damping switches:
    # within three time steps of the contact's duration
    e, t_c, dt = collide(damping, value)
    tol = 3 * dt / t_want
    assert e == pytest.approx(e_want, rel=tol, abs=1e-6)
    assert t_c == pytest.approx(t_want, rel=tol)


@pytest.mark.parametrize("damping, value", [("local", 0.7), ("viscous", 0.5)])
def test_the_collision_converges_to_its_closed_form_with_the_time_step(damping, value):
    w0 = math.sqrt(KN / (M / 2))
    if damping == "local":
        wp, wm = w0 * math.sqrt(1 + value), w0 * math.sqrt(1 - value)
        want = (math.sqrt((1 - value) / (1 + value)), 0.5 * math.pi * (1 / wp + 1 / wm))
    else:
        want = viscous_exact(value)
    coarse, fine = (collide(damping, value, safety=s)[:2] for s in (0.01, 0.0025))
    for c, f, w in zip(coarse, fine, want):
        assert abs(f - w) < 0.5 * abs(c - w)  # a quarter of the time step: at least halved
