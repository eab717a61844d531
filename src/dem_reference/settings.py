"""The settings of the dynamic references, the scene tables [dem] and [pymunk]
(docs/scene.md), and their validation; the registry (granular.solvers) names the parsers.
"""
from __future__ import annotations

from dataclasses import dataclass

DAMPING = ("local", "viscous", "none")


@dataclass(frozen=True)
class DEMSettings:
    """The explicit DEM reference (dem_reference).

    dt: time step [s] (None: safety * the critical step 2 sqrt(m_min / k_max), k_max the
    stiffest contact's kn, m_min the lightest disc's scaled mass); safety: that fraction;
    mass_scale: factor on every mass and moment of inertia (1: none; quasi-static runs may
    scale, and the record states it); damping: "local" (Cundall's non-viscous damping, each
    force component reduced by local_damping |F| against the velocity), "viscous" (contact
    dashpots at viscous_ratio of critical damping) or "none"; unbalanced_tol: a loading step
    ends when the mean resultant force on the free grains over the mean contact force is below
    it, ...; kinetic_tol: ... the kinetic energy over the contacts' elastic energy is below it,
    and the stress-controlled modes are within solver.stress_tol; max_steps: time-step cap per
    loading step; check_every: time steps between those checks; ramp_steps: a strain increment
    is applied as a constant boundary velocity over this many steps; servo_gain: fraction of
    the boundary's stiffness correction (the GEM wall update with the pore water's stiffness)
    applied per time step; servo_step_max: the largest wall travel in one time step [cm].
    """
    dt: float | None = None
    safety: float = 0.1
    mass_scale: float = 1.0
    damping: str = "local"
    local_damping: float = 0.7
    viscous_ratio: float = 0.3
    unbalanced_tol: float = 1e-3
    kinetic_tol: float = 1e-6
    max_steps: int = 2_000_000
    check_every: int = 100
    ramp_steps: int = 200
    servo_gain: float = 0.05
    servo_step_max: float = 1e-5


@dataclass(frozen=True)
class PymunkSettings:
    """pymunk (Chipmunk2D) as a qualitative rigid-contact reference (docs/dem.md).

    dt: time step [s]; damping: fraction of its velocity a grain keeps per second
    (pymunk's space damping); iterations: of Chipmunk's contact solver per step; slop:
    allowed overlap [cm] (Chipmunk's collision_slop; keep it well below the elastic
    overlaps of about 1e-3 cm); bias: fraction of an overlap left unresolved after one
    second (Chipmunk's collision_bias); speed_tol: a loading step ends when the grains' mean
    speed is below it [cm/s] and the stress-controlled modes are within solver.stress_tol;
    max_steps, check_every, ramp_steps, servo_gain, servo_step_max: as in [dem] (the servo
    uses the scene's kn as the walls' stiffness: rigid contacts have none); force_window:
    the time steps over which the servo and the stopping test average the walls' forces
    (an exponential mean), since a rigid contact's force is an impulse over one step.
    """
    dt: float = 1e-4
    damping: float = 1e-3
    iterations: int = 50
    slop: float = 1e-5
    bias: float = 1e-3
    speed_tol: float = 1e-3
    max_steps: int = 200_000
    check_every: int = 50
    ramp_steps: int = 200
    servo_gain: float = 0.15
    servo_step_max: float = 3e-5
    force_window: int = 100


def parse_dem(t) -> DEMSettings:
    """[dem] of a scene (a granular.scene table; None: the defaults), validated."""
    d = DEMSettings()
    if t is None:
        return d
    dt = t.positive("dt", None)
    safety = t.positive("safety", d.safety)
    if safety >= 1.0:
        t.fail("safety", f"must be below 1 (a fraction of the critical time step), got {safety:g}")
    ms = t.positive("mass_scale", d.mass_scale)
    damping = t.get("damping", str, d.damping)
    if damping not in DAMPING:
        t.fail("damping", f"unknown damping \"{damping}\" (known: {', '.join(DAMPING)})")
    ld = t.get("local_damping", float, d.local_damping)
    if not 0 <= ld < 1:
        t.fail("local_damping", f"must be in [0, 1), got {ld:g}")
    vr = t.get("viscous_ratio", float, d.viscous_ratio)
    if not 0 <= vr <= 1:
        t.fail("viscous_ratio", f"must be in [0, 1] (a fraction of critical damping), got {vr:g}")
    ut = t.positive("unbalanced_tol", d.unbalanced_tol)
    kt = t.positive("kinetic_tol", d.kinetic_tol)
    ints = {key: t.int_in(key, 1, hi, getattr(d, key))
            for key, hi in (("max_steps", 10**10), ("check_every", 10**6), ("ramp_steps", 10**7))}
    gain = t.positive("servo_gain", d.servo_gain)
    if gain > 1.0:
        t.fail("servo_gain", f"must be at most 1 (a fraction of the stiffness correction), "
                             f"got {gain:g}")
    smax = t.positive("servo_step_max", d.servo_step_max)
    t.done()
    return DEMSettings(dt, safety, ms, damping, ld, vr, ut, kt, servo_gain=gain,
                       servo_step_max=smax, **ints)


def parse_pymunk(t) -> PymunkSettings:
    """[pymunk] of a scene (a granular.scene table; None: the defaults), validated."""
    d = PymunkSettings()
    if t is None:
        return d
    v = {}
    for key in ("dt", "slop", "speed_tol", "servo_step_max"):
        v[key] = t.positive(key, getattr(d, key))
    for key in ("damping", "bias"):
        x = t.get(key, float, getattr(d, key))
        if not 0 < x <= 1:
            t.fail(key, f"must be in (0, 1] (a fraction kept per second), got {x:g}")
        v[key] = x
    for key, hi in (("iterations", 10_000), ("max_steps", 10**9), ("check_every", 10**6),
                    ("ramp_steps", 10**7), ("force_window", 10**6)):
        v[key] = t.int_in(key, 1, hi, getattr(d, key))
    g = t.positive("servo_gain", d.servo_gain)
    if g > 1:
        t.fail("servo_gain", f"must be at most 1, got {g:g}")
    v["servo_gain"] = g
    t.done()
    return PymunkSettings(**v)
