"""Loading protocols: stages are schedules that yield loading steps, chained.

A loading step says, for each of two boundary modes, whether it is strain-controlled (an
increment applied at the start of the step, then held) or stress-controlled (a target the
boundary control meets during the iterations). Modes are z = M eps with conjugate stresses
s = M^-T sigma (see gem/kernels.py): AXES is (eps_x, eps_y) / (sigma_x, sigma_y); PQ is
(eps_v, gamma) = (eps_x + eps_y, eps_y - eps_x) / (p, q) = ((sx + sy) / 2, (sy - sx) / 2),
with y the vertical (sigma_1) axis of the paper. Strains are logarithmic, compression
positive: d_eps_x = -dW / W.
NOTE: the paper does not say how strain is measured; logarithmic strain of the boundary's
dimensions is used, and shear strain is gamma = eps_1 - eps_2.

Solvers take the same steps; nothing here knows which solver runs them.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Iterator

import numpy as np

if TYPE_CHECKING:
    from granular.scene import Scene, Stage

AXES = np.eye(2)
PQ = np.array([[1.0, 1.0], [-1.0, 1.0]])


@dataclass(frozen=True)
class LoadStep:
    """One loading step.

    stage: index of its stage; index: step number within the stage (0-based); M: (2, 2)
    mode matrix; stress_mode: (2,) bool, True where the mode is stress-controlled; target:
    (2,) mode stresses for stress-controlled modes [dyn/cm]; dz: (2,) mode strain increments
    applied at the step start for strain-controlled modes [-]; friction: "test" or
    "preparation"; last_of_stage: True on a stage's last step; undrained: the targets are
    total stresses and the pore water takes its share (needs the scene's pore water).
    """
    stage: int
    index: int
    kind: str
    M: np.ndarray
    stress_mode: np.ndarray
    target: np.ndarray
    dz: np.ndarray
    friction: str
    last_of_stage: bool
    undrained: bool = False
    d_gamma_xy: float = 0.0  # a periodic cell's shear strain increment (strain stages) [-]
    shear_stress_mode: bool = False  # a periodic cell's shear stress-controlled
    shear_target: float = 0.0  # its target tau = -sigma_xy [dyn/cm]
    duration: float = 0.0  # > 0: a step of free motion this long, the boundary held [s]

    @property
    def stress_controlled(self) -> bool:
        """Whether any of the step's modes (a periodic cell's shear too) is stress-controlled."""
        return bool(self.stress_mode.any() or self.shear_stress_mode)

    @property
    def d_eps(self) -> np.ndarray:
        """(2,) axis strain increments applied at the step start [-]."""
        return np.linalg.solve(self.M, np.where(self.stress_mode, 0.0, self.dz))


# --------------------------------------------------------------------------- stage kinds
# Each kind of stage is one row of STAGE_KINDS: the parser of its scene keys (from
# granular.scene's table reader: t.get, t.positive, t.has, t.fail, t.int_in) and its
# loading steps, and what the shared code asks of a stage instead of matching its name.


def _stage_steps_count(t) -> int:
    return t.int_in("steps", 1, 1_000_000)


UNTIL = {"ru": "pore pressure ratio u / sigma_0 (undrained stages only) [-]",
         "double_amplitude": "double-amplitude shear strain within one cycle [-]"}


def _until(u, kind: str, undrained: bool | None = None) -> dict:
    """A shear stage's stop trigger: the stage ends after the first recorded step by which
    every listed criterion has been met (each at some step of the stage, not necessarily
    the same one), e.g. until = { ru = 0.9, double_amplitude = 0.05 }. undrained: whether
    the stage is (None: its kind's flag)."""
    out = {}
    undrained = STAGE_KINDS[kind].undrained if undrained is None else undrained
    for key in UNTIL:
        if u.has(key):
            v = u.positive(key)
            if key == "ru" and not undrained:
                u.fail(key, "a pore pressure ratio needs an undrained stage (undrained_shear, "
                       "or simple_shear with normal = \"undrained\")")
            if v > 1:
                u.fail(key, f"must be at most 1, got {v:g}")
            out[key] = v
    u.done()
    if not out:
        u.fail("ru", f"give at least one of {', '.join(UNTIL)}")
    return out


def _parse_isotropic(t) -> dict:
    v = {"pressures": t.get("pressures", "floats")}
    if any(p <= 0 for p in v["pressures"]):
        t.fail("pressures", "every pressure must be positive [dyn/cm]")
    return v


def _parse_stress(t) -> dict:
    v = {"sigma_x": t.get("sigma_x", "floats"), "sigma_y": t.get("sigma_y", "floats")}
    if len(v["sigma_x"]) != len(v["sigma_y"]):
        t.fail("sigma_y", "must have as many entries as sigma_x")
    if any(s <= 0 for s in v["sigma_x"] + v["sigma_y"]):
        t.fail("sigma_x", "stresses must be positive (compression) [dyn/cm]")
    return v


def _check_increments(t, v: dict, keys) -> None:
    """Refuse a strain increment of a loading step above 0.01 (those of `keys` in v)."""
    for k in keys:
        if k in v and abs(v[k]) > 0.01:
            t.fail(k, f"a loading step's strain increment must be at most 0.01, got {v[k]:g}")


def _parse_strain(t) -> dict:
    v = {"d_eps_x": t.get("d_eps_x", float, 0.0), "d_eps_y": t.get("d_eps_y", float, 0.0),
         "steps": _stage_steps_count(t)}
    if t.has("d_gamma_xy"):  # a periodic cell's shear (the scene checks the boundary)
        v["d_gamma_xy"] = t.get("d_gamma_xy", float)
    _check_increments(t, v, ("d_eps_x", "d_eps_y", "d_gamma_xy"))
    return v


def _parse_mixed_shear(t) -> dict:
    v = {"d_gamma": t.get("d_gamma", float), "p": t.positive("p"),
         "steps": _stage_steps_count(t)}
    _check_increments(t, v, ("d_gamma",))
    return v


def _parse_shear(kind: str) -> Callable:
    """The parser of a stress-controlled shear stage: q targets or a cyclic programme,
    the mean stress p when undrained, an optional until."""
    def parse(t) -> dict:
        v = {}
        if STAGE_KINDS[kind].undrained:
            v["p"] = t.positive("p")
        if t.has("q") == t.has("cyclic"):
            t.fail("q", "give either q = [...] (targets) or a cyclic = {...} table, not both or neither")
        if t.has("q"):
            v["q"] = t.get("q", "floats")
        else:
            v["cyclic"] = _cyclic(t)
        if t.has("until"):
            v["until"] = _until(t.get("until", "table"), kind)
        return v
    return parse


def _cyclic(t) -> dict:
    """A stage's cyclic = { increment, amplitude, cycles } (granular.protocols.cyclic_targets)."""
    c = t.get("cyclic", "table")
    inc = c.positive("increment")
    amp = c.positive("amplitude")
    cyc = c.get("cycles", int)
    m = amp / inc
    if abs(m - round(m)) > 1e-9 * m:
        c.fail("amplitude", f"must be a whole number of increments ({amp:g} / {inc:g} = {m:g})")
    if not 1 <= round(m) <= 10_000:
        c.fail("increment", f"gives {m:g} steps to the amplitude; 1 to 10,000 allowed")
    if not 1 <= cyc <= 10_000:
        c.fail("cycles", f"must be between 1 and 10,000, got {cyc}")
    c.done()
    return {"increment": inc, "amplitude": amp, "cycles": cyc}


#: what a simple shear stage holds on the normal axes: constant volume (both strains
#: zero), constant normal stress sigma_n on y with x's strain zero, or undrained (the
#: same, sigma_n a total stress with the pore water)
SIMPLE_SHEAR_NORMAL = ("constant_volume", "constant_stress", "undrained")


def _parse_simple_shear(t) -> dict:
    """A periodic cell's simple shear: the shear gamma_xy strain-controlled (d_gamma,
    steps) or stress-controlled (tau = [...] or cyclic = {...}, the shear stress
    tau = -sigma_xy resisting a positive gamma_xy), the normal axes as `normal` says."""
    v = {"normal": t.get("normal", str, "constant_volume")}
    if v["normal"] not in SIMPLE_SHEAR_NORMAL:
        t.fail("normal", f"must be one of {', '.join(SIMPLE_SHEAR_NORMAL)}, got "
               f"\"{v['normal']}\"")
    v["undrained"] = v["normal"] == "undrained"
    if v["normal"] != "constant_volume":
        v["sigma_n"] = t.positive("sigma_n")
    given = [k for k in ("d_gamma", "tau", "cyclic") if t.has(k)]
    if len(given) != 1:
        t.fail("tau", "give one of d_gamma (with steps), tau = [...] or cyclic = {...}")
    if given[0] == "d_gamma":
        v["d_gamma"] = t.get("d_gamma", float)
        v["steps"] = _stage_steps_count(t)
        _check_increments(t, v, ("d_gamma",))
    elif given[0] == "tau":
        v["tau"] = t.get("tau", "floats")
    else:
        v["cyclic"] = _cyclic(t)
    if t.has("until"):
        if "d_gamma" in v:
            t.fail("until", "ends a stress-controlled shear (tau or cyclic), not d_gamma steps")
        v["until"] = _until(t.get("until", "table"), "simple_shear", v["undrained"])
    return v


def _parse_motion(t) -> dict:
    """Free motion in time (the dynamic solvers): `duration` seconds with the boundary
    held, recorded in `steps` equal loading steps (default 1)."""
    v = {"duration": t.positive("duration"), "steps": t.int_in("steps", 1, 1_000_000, 1)}
    return v


def _motion_steps(v):
    return [(AXES, (False, False), (0.0, 0.0), (0.0, 0.0), False, 0.0, False, 0.0,
             v["duration"] / v["steps"])] * v["steps"]


def _parse_biaxial(t) -> dict:
    """The biaxial test: y (the axial, sigma_1 axis) compressed by d_eps a step to the
    stage's axial strain eps_end, x held at the confining stress sigma_3 (drained), or at
    the total confining stress with the pore water taking its share (undrained = true)."""
    v = {"sigma_3": t.positive("sigma_3"), "d_eps": t.get("d_eps", float),
         "eps_end": t.get("eps_end", float), "undrained": t.get("undrained", bool, False)}
    if not 0.0 < abs(v["d_eps"]) <= 0.01:
        t.fail("d_eps", f"a loading step's strain increment must be in (0, 0.01] in size, got "
               f"{v['d_eps']:g}")
    n = v["eps_end"] / v["d_eps"]
    if not 1 <= round(n) <= 1_000_000 or abs(n - round(n)) > 1e-6 * max(n, 1.0):
        t.fail("eps_end", f"must be a whole number (1 to 1,000,000) of d_eps steps "
               f"({v['eps_end']:g} / {v['d_eps']:g} = {n:g})")
    v["steps"] = int(round(n))
    return v


def _biaxial_steps(v):
    return [(AXES, (True, False), (v["sigma_3"], 0.0), (0.0, v["d_eps"]), v["undrained"])] \
        * v["steps"]


def stage_undrained(stage) -> bool:
    """Whether a stage is undrained: its kind's flag, or for a kind that may be either
    (biaxial, simple_shear) its parsed `undrained` value."""
    return bool(STAGE_KINDS[stage.kind].undrained or stage.values.get("undrained", False))


def _simple_shear_steps(v):
    held = v["normal"] != "constant_volume"
    normal = (AXES, (False, held), (0.0, v.get("sigma_n", 0.0)), (0.0, 0.0), v["undrained"])
    if "d_gamma" in v:
        return [(*normal, v["d_gamma"], False, 0.0)] * v["steps"]
    taus = v["tau"] if "tau" in v else cyclic_targets(**v["cyclic"])
    return [(*normal, 0.0, True, tau) for tau in taus]


# the steps of each kind: (M, stress-controlled modes, targets, strain increments,
# undrained[, d_gamma_xy, shear stress-controlled, its target]) of each loading step,
# from the stage's values
def _isotropic_steps(v):
    return [(AXES, (True, True), (p, p), (0.0, 0.0), False) for p in v["pressures"]]


def _stress_steps(v):
    return [(AXES, (True, True), (sx, sy), (0.0, 0.0), False)
            for sx, sy in zip(v["sigma_x"], v["sigma_y"])]


def _strain_steps(v):
    return [(AXES, (False, False), (0.0, 0.0), (v["d_eps_x"], v["d_eps_y"]), False,
             v.get("d_gamma_xy", 0.0))] * v["steps"]


def _mixed_shear_steps(v):
    return [(PQ, (True, False), (v["p"], 0.0), (0.0, v["d_gamma"]), False)] * v["steps"]


def _constant_volume_shear_steps(v):
    return [(PQ, (False, True), (0.0, q), (0.0, 0.0), False) for q in shear_programme(v)]


def _undrained_shear_steps(v):
    return [(PQ, (True, True), (v["p"], q), (0.0, 0.0), True) for q in shear_programme(v)]


@dataclass(frozen=True)
class StageKind:
    """One kind of loading stage.

    name: its `kind` in a scene; meaning: one line of what it does; parse: its scene keys'
    parser (a stage's table -> its values); steps: its loading steps (values -> (M,
    stress_mode, target, dz, undrained[, d_gamma_xy]) each); strain: every step
    strain-controlled on both axes (the only kind boundary discs and a periodic box or
    cell can run); shear: a
    programme of shear-stress targets q, given or cyclic, that `until` can end early;
    undrained: the pore water takes its share (needs the scene's [pore_water]);
    cell_shear: the periodic cell's simple shear (tau = -sigma_xy against gamma_xy), which
    a cyclic report reads in place of q against gamma; dynamic: free motion in time, no
    quasi-static end (the time-stepping solvers only; GEM refuses it).
    """
    name: str
    meaning: str
    parse: Callable
    steps: Callable
    strain: bool = False
    shear: bool = False
    undrained: bool = False
    cell_shear: bool = False
    dynamic: bool = False


STAGE_KINDS = {k.name: k for k in (
    StageKind("isotropic", "stress-controlled isotropic consolidation through the listed "
              "pressures", _parse_isotropic, _isotropic_steps),
    StageKind("stress", "stress-controlled biaxial path: sigma_x[k], sigma_y[k] per step",
              _parse_stress, _stress_steps),
    StageKind("strain", "strain-controlled: d_eps_x, d_eps_y (and a periodic cell's "
              "d_gamma_xy) per step for `steps` steps",
              _parse_strain, _strain_steps, strain=True),
    StageKind("mixed_shear", "strain-controlled shear d_gamma per step at constant mean "
              "stress p", _parse_mixed_shear, _mixed_shear_steps),
    StageKind("constant_volume_shear", "stress-controlled shear q at constant volume (q list "
              "or cyclic)", _parse_shear("constant_volume_shear"),
              _constant_volume_shear_steps, shear=True),
    StageKind("undrained_shear", "stress-controlled shear q at constant total mean stress p, "
              "undrained", _parse_shear("undrained_shear"), _undrained_shear_steps,
              shear=True, undrained=True),
    StageKind("biaxial", "the biaxial test: y compressed by d_eps a step to the axial strain "
              "eps_end, x held at the confining stress sigma_3, drained or undrained",
              _parse_biaxial, _biaxial_steps),
    StageKind("simple_shear", "a periodic cell's simple shear gamma_xy, strain- (d_gamma) or "
              "stress-controlled (tau list or cyclic), at constant volume, constant normal "
              "stress sigma_n or undrained", _parse_simple_shear, _simple_shear_steps,
              cell_shear=True),
    StageKind("motion", "free motion for `duration` seconds with the boundary held, in "
              "`steps` recorded steps (the dynamic solvers: launched discs, collisions)",
              _parse_motion, _motion_steps, strain=True, dynamic=True),
)}


def stage_steps(stage: Stage, k: int) -> Iterator[LoadStep]:
    """The loading steps of one stage (its kind's row of STAGE_KINDS)."""
    rows = STAGE_KINDS[stage.kind].steps(stage.values)
    for n, (M, mode, target, dz, undrained, *shear) in enumerate(rows):
        yield LoadStep(k, n, stage.kind, M, np.array(mode, bool), np.asarray(target, float),
                       np.asarray(dz, float), stage.friction, n == len(rows) - 1, undrained,
                       *shear)


def cyclic_targets(increment: float, amplitude: float, cycles: int) -> list[float]:
    """Shear-stress targets of a cyclic programme [dyn/cm]: from 0 up to +amplitude, down to
    -amplitude and back to 0 in steps of `increment`, `cycles` times (the paper: +-2.5e3 a
    step, amplitude 2.5e4, 40 steps a cycle)."""
    m = int(round(amplitude / increment))
    one = [increment * k for k in range(1, m + 1)]
    one += [amplitude - increment * k for k in range(1, 2 * m + 1)]
    one += [-amplitude + increment * k for k in range(1, m + 1)]
    return one * cycles


def shear_programme(v: dict) -> list[float]:
    """The q targets of a shear stage: its list, or its cyclic programme."""
    if "q" in v:
        return list(v["q"])
    c = v["cyclic"]
    return cyclic_targets(c["increment"], c["amplitude"], c["cycles"])


def programme(scene: Scene) -> Iterator[LoadStep]:
    """All loading steps of a scene, stage after stage."""
    for k, stage in enumerate(scene.stages):
        yield from stage_steps(stage, k)


def count_steps(scene: Scene) -> int:
    """Number of loading steps in the scene's programme."""
    return sum(1 for _ in programme(scene))


def cycle_of_steps(q: np.ndarray) -> np.ndarray:
    """The (1-based) cycle of each step of a shear stage from its q targets or values: a
    cycle starts where q crosses 0 upwards (the programme goes 0 -> +amp -> -amp -> 0)."""
    qs = np.concatenate([[0.0], np.asarray(q, float)])
    return np.maximum(np.cumsum((qs[:-1] <= 0) & (qs[1:] > 0)), 1)


def double_amplitude(gamma: np.ndarray, cycle: np.ndarray) -> np.ndarray:
    """Double-amplitude shear strain reached so far within each step's cycle: max - min of
    gamma over the cycle's steps up to this one [-]."""
    gamma, cycle = np.asarray(gamma, float), np.asarray(cycle)
    da = np.zeros(len(gamma))
    for c in np.unique(cycle):
        m = cycle == c
        g = gamma[m]
        da[m] = np.maximum.accumulate(g) - np.minimum.accumulate(g)
    return da


def until_met(until: dict, sigma0: float, q, gamma, u=None) -> bool:
    """True when every criterion of a stage's `until` trigger has been met by some recorded
    step of the stage: ru (u / sigma0 >= ru) and double_amplitude (within one cycle).
    q, gamma, u: the stage's recorded values so far [dyn/cm, -, dyn/cm]."""
    met = True
    if "ru" in until:
        met &= u is not None and len(u) > 0 and float(np.max(u)) / sigma0 >= until["ru"]
    if "double_amplitude" in until:
        da = double_amplitude(gamma, cycle_of_steps(q))
        met &= len(da) > 0 and float(da.max()) >= until["double_amplitude"]
    return bool(met)
