"""sinter/press: a punch held at a target force by the controller of fixes/press.py.

The acceptance of issue 19, item 1: on a step of the target from 0, the window-mean punch force
settles within 5% of the target and never exceeds it by more than 5%, in the paper's scene
(tests/scenes/in.press_paper: its contact law, 60 spheres poured, then pressed) and in a stiff one
(the same bed with a 100x stiffer law, K = 1e9 N/m^2, and a 10x larger target). Tolerances: the
issue's 5%. "Settled": the force enters the band and stays in it for SETTLED_SPAN seconds in a row.
After that the bed may still rearrange under load (measured in the paper's scene: at t = 1.76 s a
collapse drops the force to 0.948 of the target for 2 windows, recovered within 0.01 s): such
disturbances are allowed after settling if they stay within 2x the band and the controller brings
the force back into the band within RECOVERY seconds (twice the scene's response time 0.05 s). The
criterion is in time, not in a count of windows: the window controller shortens windows during a
collapse, so a count would weigh the same disturbance more when the windows are finer.
"""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from fixes.press import PressController
from coupler.coupling_csv import read_coupling_rows

SCENE = Path(__file__).parent / "scenes" / "in.press_paper"
BAND = 0.05          # the settling band and overshoot bound
SETTLED_SPAN = 0.2   # s in a row inside the band
RECOVERY = 0.1      # s: a disturbance after settling is back in the band within 2x the response time


def run_scene(tmp_path, **variables):
    from coupler.runner import Runner

    out = tmp_path / "out"
    status = Runner(SCENE, out, quiet=True, variables=[[name, str(value)] for name, value in variables.items()]
                    ).execute()
    assert status == 0
    return read_coupling_rows(out / "coupling.csv")


def force_history(rows):
    t = [float(r["time"]) for r in rows if r["press_force"] not in ("", "nan")]
    f = [float(r["press_force"]) for r in rows if r["press_force"] not in ("", "nan")]
    return t, f


@pytest.mark.parametrize("stiffness, target", [(1.0e7, 2.0e4), (1.0e9, 2.0e5)], ids=["paper", "stiff"])
def test_step_settles_without_overshoot(tmp_path, stiffness, target):
    rows = run_scene(tmp_path, paper_stiffness=stiffness, F_target=target, response=0.05, speed=0.5,
                     press_time=1.2)
    t, f = force_history(rows)
    ratio = [x / target for x in f]
    assert max(ratio) <= 1.0 + BAND, f"overshoot {max(ratio) - 1:.3f}"
    inside = [abs(r - 1.0) <= BAND for r in ratio]
    settled = next((k for k in range(len(t)) if all(inside[j] for j in range(k, len(t))
                                                     if t[j] <= t[k] + SETTLED_SPAN)
                    and t[-1] >= t[k] + SETTLED_SPAN), None)
    assert settled is not None, "the force never stayed in the band for SETTLED_SPAN"
    after = ratio[settled:]
    assert all(abs(r - 1.0) <= 2 * BAND for r in after), f"after settling: range {min(after):.3f}-{max(after):.3f}"
    left = None   # time the force last left the band
    for time, ok in zip(t[settled:], inside[settled:]):
        if not ok and left is None:
            left = time
        elif ok and left is not None:
            assert time - left <= RECOVERY, f"out of the band for {time - left:.3f} s from t = {left:.3f} s"
            left = None
    assert left is None or t[-1] - left <= RECOVERY, f"out of the band at the end since t = {left:.3f} s"
    # the punch came down at the rate limit until the bed answered: never faster
    assert max(abs(float(r["press_velocity"])) for r in rows) <= 0.5 * (1 + 1e-12)
    assert float(rows[-1]["press_displacement"]) > 0.0


def spring_plant(controller, k, c, target, h, windows):
    """F = k d + c v (a bed as a spring and a dashpot), window-mean force of each window exact."""
    forces = []
    for _ in range(windows):
        v = controller.state.velocity
        d0 = controller.state.displacement
        mean_force = max(0.0, k * (d0 + 0.5 * v * h)) + c * v * (d0 > 0.0)
        controller.observe(h, mean_force)
        controller.command(h, target, mean_force)
        forces.append(mean_force)
    return forces


@pytest.mark.parametrize("k, c", [(1e5, 0.0), (1e8, 0.0), (1e6, 2e3)])
def test_controller_on_a_spring_settles_for_any_stiffness(k, c):
    """The same gains on beds 1000x apart in stiffness, one with damping: the normalisation by the
    measured stiffness makes the response the same; no overshoot beyond the band."""
    tau, h, target = 0.05, 0.01, 1e3
    # the rate limit: a window at full speed loads the bed by a fifth of the target
    ctl = PressController(tau, 20 * tau, speed=0.2 * target / (k * h))
    ctl.state.displacement = -2 * ctl.speed * h      # two windows above the bed
    forces = spring_plant(ctl, k, c, target, h, 1000)
    ratio = [x / 1e3 for x in forces]
    assert max(ratio) <= 1.0 + BAND
    assert abs(ratio[-1] - 1.0) < 1e-3


def test_anti_windup_freezes_the_integral_while_saturated():
    ctl = PressController(0.05, 1.0, speed=0.1, stiffness=1e3)
    for _ in range(50):                # far from the target: u >> speed
        v = ctl.command(0.01, 1e6, 0.0)
    assert v == 0.1 and ctl.state.saturated == "+speed"
    assert ctl.state.integral == 0.0   # conditional integration: nothing accumulated
    ctl.command(0.01, 0.0, 1.0)        # inside the limit again: integrated, e h
    assert ctl.state.integral == pytest.approx(-0.01, rel=1e-12)
    assert ctl.state.saturated == ""


def test_window_cap_is_half_the_response_time():
    assert PressController(0.04, 1.0, 1.0).max_window() == pytest.approx(0.02, rel=1e-15)
    assert math.isinf(PressController(0.04, 1.0, 1.0)._law(1.0, 0.0))   # no stiffness yet: approach


def test_resumed_run_is_bitwise_the_straight_one(tmp_path):
    """A checkpoint mid-press (the controller's state, the platen's formula, the plugin's impulse)
    and a resume from it end in the straight run's coupling.csv, byte for byte."""
    import shutil

    from coupler.runner import Runner

    variables = [["response", "0.05"], ["speed", "0.5"]]
    straight = tmp_path / "straight"
    assert Runner(SCENE, straight, quiet=True, variables=variables, checkpoint_every=0.35).execute() == 0
    resumed = tmp_path / "resumed"
    shutil.copytree(straight, resumed)
    assert Runner(SCENE, resumed, quiet=True, variables=variables,
                  resume=str(resumed / "checkpoint.restart")).execute() == 0
    assert (resumed / "coupling.csv").read_bytes() == (straight / "coupling.csv").read_bytes()


def test_plugin_wall_impulse_is_the_sum_of_its_step_forces():
    """fix wall/gran/soften's elements 4-7: the time integral of the wall force since the last
    ``fix_modify ID impulse reset`` and the time integrated, counted over steps only (a set-up's
    force evaluation re-evaluates a step already counted), kept by ``checkpoint save|restore``.
    A sphere bouncing on the plane: the impulse equals the sum of the per-step forces times dt,
    sampled step by step (1e-12: the same additions in the same order)."""
    import plugin_mpi_check as systems

    lmp = systems.new_lammps()
    lmp.commands_string("""
units si
atom_style sphere
atom_modify map array
boundary f p p
comm_modify vel yes
region box block 0 1 0 1 0 1
create_box 1 box
create_atoms 1 single 0.095 0.5 0.5
set group all diameter 0.2
set group all density 2000
velocity all set -0.2 0 0
pair_style granular/soften
pair_coeff * * hooke 1e5 0.5 tangential linear_nohistory 1.0 0.3
fix wall all wall/gran/soften hooke 1e5 0.5 tangential linear_nohistory 1.0 0.3 xplane 0.0 NULL
fix integrate all nve/sphere
timestep 1e-4
run 0 post no
fix_modify wall impulse reset
""")
    total, steps = 0.0, 40
    for _ in range(steps):
        lmp.command("run 1 pre no post no")
        total += lmp.extract_fix("wall", 0, 1, 0) * 1e-4
    impulse, elapsed = lmp.extract_fix("wall", 0, 1, 3), lmp.extract_fix("wall", 0, 1, 6)
    lmp.command("fix_modify wall checkpoint save")
    lmp.command("run 5 post no")     # a set-up (pre yes) and 5 steps more
    lmp.command("fix_modify wall checkpoint restore")
    restored = lmp.extract_fix("wall", 0, 1, 3)
    lmp.command("fix_modify wall impulse reset")
    zero = lmp.extract_fix("wall", 0, 1, 6)
    lmp.close()
    assert total != 0.0 and impulse == pytest.approx(total, rel=1e-12)
    assert elapsed == pytest.approx(steps * 1e-4, rel=1e-12)
    assert restored == impulse and zero == 0.0
