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
from typing import Iterator

import numpy as np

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

    @property
    def d_eps(self) -> np.ndarray:
        """(2,) axis strain increments applied at the step start [-]."""
        return np.linalg.solve(self.M, np.where(self.stress_mode, 0.0, self.dz))


def stage_steps(stage: Stage, k: int) -> Iterator[LoadStep]:
    """The loading steps of one stage."""
    v = stage.values

    def step(n, total, M, mode, target, dz, undrained=False):
        return LoadStep(k, n, stage.kind, M, np.array(mode, bool), np.asarray(target, float),
                        np.asarray(dz, float), stage.friction, n == total - 1, undrained)

    if stage.kind == "isotropic":
        ps = v["pressures"]
        for n, p in enumerate(ps):
            yield step(n, len(ps), AXES, (True, True), (p, p), (0.0, 0.0))
    elif stage.kind == "stress":
        sx, sy = v["sigma_x"], v["sigma_y"]
        for n in range(len(sx)):
            yield step(n, len(sx), AXES, (True, True), (sx[n], sy[n]), (0.0, 0.0))
    elif stage.kind == "strain":
        for n in range(v["steps"]):
            yield step(n, v["steps"], AXES, (False, False), (0.0, 0.0),
                       (v["d_eps_x"], v["d_eps_y"]))
    elif stage.kind == "mixed_shear":
        for n in range(v["steps"]):
            yield step(n, v["steps"], PQ, (True, False), (v["p"], 0.0), (0.0, v["d_gamma"]))
    elif stage.kind == "constant_volume_shear":
        qs = shear_programme(v)
        for n, q in enumerate(qs):
            yield step(n, len(qs), PQ, (False, True), (0.0, q), (0.0, 0.0))
    elif stage.kind == "undrained_shear":
        qs = shear_programme(v)
        for n, q in enumerate(qs):
            yield step(n, len(qs), PQ, (True, True), (v["p"], q), (0.0, 0.0), undrained=True)
    else:  # scene validation admits only the kinds above
        raise ValueError(f"unknown stage kind {stage.kind!r}")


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
