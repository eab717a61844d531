"""A shear stage's `until` trigger: it ends the stage after the first recorded step by
which every listed onset criterion has been met, and a resumed run decides as the
uninterrupted one."""
from pathlib import Path

import numpy as np
import pytest

from gemlab.api import run
from granular.errors import InputError
from granular.protocols import cycle_of_steps, double_amplitude
from granular.runfile import open_run
from granular.scene import parse_scene

ROOT = Path(__file__).resolve().parents[2]


def cyclic_text(until="until = { ru = 0.9, double_amplitude = 0.05 }", n=40):
    text = (ROOT / "scenes" / "undrained_cyclic_paper.toml").read_text()
    text = text.replace("n_discs = 400 ", f"n_discs = {n} ").replace(
        "cyclic = { increment = 2.5e3, amplitude = 2.5e4, cycles = 4 }",
        f"cyclic = {{ increment = 5.25e3, amplitude = 5.25e4, cycles = 2 }}\n{until}")
    return text.replace('method = "jacobi"', 'method = "twolevel"')


def test_cycles_and_double_amplitude_by_hand():
    q = [1, 2, 1, 0, -1, -2, -1, 0, 1, 2, 1, 0]
    np.testing.assert_array_equal(cycle_of_steps(q), [1] * 8 + [2] * 4)
    g = [0.0, 0.01, 0.0, -0.02, -0.03, 0.0, 0.0, 0.0, 0.05, 0.02, 0.0, 0.0]
    np.testing.assert_allclose(double_amplitude(g, cycle_of_steps(q)),
                               [0, .01, .01, .03, .04, .04, .04, .04, 0, .03, .05, .05])


@pytest.mark.parametrize("until, message", [
    ("until = { ru = 1.5 }", "must be at most 1"),
    ("until = { }", "give at least one of"),
    ("until = { ru = 0.9, strain = 0.05 }", "unknown key"),
])
def test_bad_triggers_are_named(until, message):
    with pytest.raises(InputError, match=message):
        parse_scene(cyclic_text(until), base=ROOT / "scenes")


def test_a_pore_pressure_trigger_needs_an_undrained_stage():
    text = cyclic_text("until = { ru = 0.9 }").replace(
        'kind = "undrained_shear"\np = 1.5e5', 'kind = "constant_volume_shear"')
    with pytest.raises(InputError, match="needs an undrained stage"):
        parse_scene(text, base=ROOT / "scenes")


def met_so_far(st, sigma0):
    """(u/sigma_0 >= 0.9 reached, double amplitude >= 5% reached) after each step,
    computed here from q, gamma and u alone."""
    ru = np.maximum.accumulate(st["u"].to_numpy() / sigma0) >= 0.9
    q, g = st["q"].to_numpy(), st["gamma"].to_numpy()
    da, prev = [], 0.0
    for n, (qk, gk) in enumerate(zip(q, g)):
        if n == 0 or prev <= 0 < qk:  # a new cycle starts where q crosses 0 upwards
            lo = hi = gk
        lo, hi = min(lo, gk), max(hi, gk)
        da.append(hi - lo)
        prev = qk
    return ru, np.maximum.accumulate(np.array(da)) >= 0.05


class Stop(KeyboardInterrupt):
    pass


def test_the_stage_ends_at_the_first_step_meeting_both_and_a_resume_agrees(tmp_path):
    scene = parse_scene(cyclic_text(), base=ROOT / "scenes")
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    run(scene, a, progress=False)
    with open_run(a) as rf:
        st = rf.steps[rf.steps["stage"] == 1]
        total = rf.attrs["total_steps"]
        assert rf.status == "complete" and len(st) < 80  # ended before its 2 cycles
        ru, da = met_so_far(st, 1.5e5)
        both = ru & da
        assert both[-1] and not both[:-1].any()
        assert f"ended by its until trigger after loading step {rf.n_steps} of {total}" \
            in rf.reason
        ended_at = rf.n_steps
    assert ended_at > 12

    def stop(done, total, *_):
        if done == ended_at - 6:
            raise Stop()
    with pytest.raises(Stop):
        run(scene, b, progress=False, monitor=stop)
    run(scene, b, progress=False, resume=True)
    with open_run(a) as ra, open_run(b) as rb:
        assert rb.digest() == ra.digest() and rb.reason == ra.reason
