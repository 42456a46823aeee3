"""fix sinter/soften: temperature-softened contact stiffness in real coupled LAMMPS runs.

Closed forms (docs/model.md sec. 2): the paper's contact law in the plugin, pair (eq 2-3, 7-12)
F = K s_ij (delta / (2R))^2 pi (R^2 - d^2/4), s_ij = 2 s_i s_j / (s_i + s_j); wall (eq 13-17)
F = K s_i (delta / R)^2 pi (2 R delta - delta^2); softening s = max(1 - theta/theta*, K_min/K_0).
At rest under a constant force F_applied (fix addforce) the contact force equals it, so the
settled overlap is the root of F(delta) = F_applied.
"""
from __future__ import annotations

import math
import types

import numpy as np
import pytest
from scipy.optimize import brentq

from conftest import run_script_in_process
from coupler.coupling_csv import read_coupling_rows

R = 0.075                 # m, the paper's radius
K_CONTACT = 1e7           # N/m^2, the paper's K_p = K_w
THETA_STAR = 500.0        # K
KMIN_RATIO = 0.01         # the paper's K_min / K_0
PRESS = 40.0              # N, pushes the upper sphere onto the lower one (or the wall)
# The settled state is a rest point of the damped dynamics: after the run the velocity has decayed
# by ~e^-30 (drag 20 N s/m on 3.5 kg for 2 s plus contact damping), so the overlap equals the
# closed-form root to round-off; 1e-6 is the acceptance line.
SETTLED_RTOL = 1e-6

PAIR_COEFF = "zohdi 1e7 0.1 2.0 damping coeff_restitution tangential linear_nohistory 1.0 0.1"


def factor(theta):
    return max(1.0 - theta / THETA_STAR, KMIN_RATIO)


def pair_force(delta, s_eff):
    d = 2 * R - delta
    return K_CONTACT * s_eff * (delta / (2 * R)) ** 2 * math.pi * (R * R - d * d / 4)


def wall_force(delta, s):
    return K_CONTACT * s * (delta / R) ** 2 * math.pi * (2 * R * delta - delta * delta)


def settled_overlap(force, s):
    return brentq(lambda delta: force(delta, s) - PRESS, 1e-9, R, xtol=1e-16, rtol=1e-15)


def run_script(tmp_path, text, name="in.test"):
    return run_script_in_process(tmp_path, text, name)


def final_positions(out_dir):
    rows = np.loadtxt(out_dir / "final.dump", skiprows=9, ndmin=2)
    return rows[np.argsort(rows[:, 0])]


def coupling_rows(out_dir):
    return read_coupling_rows(out_dir / "coupling.csv")


def two_spheres(theta_lower, theta_upper, steps=2000, conductivity=0.0, capacity=100.0, extra=""):
    return f"""
units si
atom_style sphere
atom_modify map array
boundary f f f
comm_modify vel yes
region box block -0.5 0.5 -0.5 0.5 -0.5 0.5 units box
create_box 1 box
create_atoms 1 single 0.0 0.0 0.0 units box
create_atoms 1 single 0.14 0.0 0.0 units box
set group all diameter {2 * R}
set group all density 2000
group upper id 2
pair_style granular/soften
pair_coeff * * {PAIR_COEFF}
fix integrate upper nve/sphere
fix press upper addforce -{PRESS} 0.0 0.0
fix drag upper viscous 20.0
timestep 1e-3
fix heat all sinter/thermal temperature {theta_lower} capacity {capacity} conductivity {conductivity}
fix soft all sinter/soften law zohdi theta_star {THETA_STAR} kmin_ratio {KMIN_RATIO}
set atom 2 d_temperature {theta_upper}
sinter/stagger dt_max 0.02
{extra}
run {steps}
write_dump all custom final.dump id x y z d_temperature d_stiffness modify sort id format float %.17g
"""


@pytest.mark.parametrize("theta_upper", [300.0, 450.0, 600.0], ids=["cold", "hot", "above_theta_star"])
def test_heated_sphere_sinks_to_the_softened_closed_form(tmp_path, theta_upper):
    status, summary, _ = run_script(tmp_path, two_spheres(300.0, theta_upper))
    assert status == 0, summary["exit"]
    final = final_positions(tmp_path / "out")
    s_lower, s_upper = factor(300.0), factor(theta_upper)
    np.testing.assert_array_equal(final[:, 5], [s_lower, s_upper])
    delta = 2 * R - (final[1, 1] - final[0, 1])
    expected = settled_overlap(pair_force, 2 * s_lower * s_upper / (s_lower + s_upper))
    assert delta == pytest.approx(expected, rel=SETTLED_RTOL)
    cold = settled_overlap(pair_force, s_lower)
    if theta_upper > 300.0:
        assert delta > 1.1 * cold   # heating one sphere sinks it measurably (>10% here)


def test_sphere_on_heated_wall(tmp_path):
    """The sphere touching a wall held at 450 K takes its temperature (sinter/thermal fixed wall)
    and its wall contact softens by s(450 K) = 0.1 (fix wall/gran/soften, eq 13-17)."""
    text = f"""
units si
atom_style sphere
atom_modify map array
boundary f f f
comm_modify vel yes
region box block -0.5 0.5 -0.5 0.5 -0.5 0.5 units box
create_box 1 box
create_atoms 1 single {-0.5 + R - 0.002} 0.0 0.0 units box
set group all diameter {2 * R}
set group all density 2000
pair_style granular/soften
pair_coeff * * {PAIR_COEFF}
fix floor all wall/gran/soften {PAIR_COEFF} xplane -0.5 NULL contacts
fix integrate all nve/sphere
fix press all addforce -{PRESS} 0.0 0.0
fix drag all viscous 20.0
timestep 1e-3
fix heat all sinter/thermal temperature 300 capacity 100 conductivity 100 wall floor fixed 450
fix soft all sinter/soften law zohdi theta_star {THETA_STAR} kmin_ratio {KMIN_RATIO}
sinter/stagger dt_max 0.02
run 2000
write_dump all custom final.dump id x y z d_temperature d_stiffness modify sort id format float %.17g
"""
    status, summary, _ = run_script(tmp_path, text)
    assert status == 0, summary["exit"]
    final = final_positions(tmp_path / "out")
    assert final[0, 4] == 450.0
    assert final[0, 5] == pytest.approx(factor(450.0), rel=1e-15)
    delta = R - (final[0, 1] - (-0.5))
    assert delta == pytest.approx(settled_overlap(wall_force, factor(450.0)), rel=SETTLED_RTOL)
    assert delta > 1.5 * settled_overlap(wall_force, factor(300.0))


def test_heating_then_cooling_restores_the_overlap():
    """The same two spheres in one LAMMPS instance: write the factors from temperatures set by
    hand (SoftenFix.write_factors, the fix's per-iteration step), settle, heat, settle, cool."""
    from coupler.engine import Engine
    from coupler.errors import Where
    from fixes.fix_soften import SoftenFix
    from fixes.plugin import ensure_built, load_command

    with Engine() as eng:
        eng.command(load_command(ensure_built(eng.comm)))
        for line in two_spheres(300.0, 300.0).splitlines():
            if line.strip() and not line.startswith(("fix heat", "fix soft", "set atom 2 d_", "sinter/", "run",
                                                     "write_dump")):
                eng.command(line)
        eng.add_fields(["temperature", "stiffness"])
        fx = SoftenFix("soft", "all", ["law", "zohdi", "theta_star", str(THETA_STAR)], Where("test", 1))
        fx.declare(eng)
        fx.setup(types.SimpleNamespace(engine=eng))
        overlaps = []
        for theta_upper in (300.0, 450.0, 300.0):
            temperature = eng.field("temperature")
            temperature[...] = np.where(eng.tags() == 2, theta_upper, 300.0)
            fx.write_factors(eng)
            eng.command("run 2000")
            x = eng.atoms("x")[np.argsort(eng.tags())]
            overlaps.append(2 * R - (x[1, 0] - x[0, 0]))
    s_cold, s_hot = factor(300.0), factor(450.0)
    cold = settled_overlap(pair_force, s_cold)
    hot = settled_overlap(pair_force, 2 * s_cold * s_hot / (s_cold + s_hot))
    np.testing.assert_allclose(overlaps, [cold, hot, cold], rtol=SETTLED_RTOL)


# ---- script errors before step 0 -------------------------------------------------------------

def test_plain_granular_pair_style_is_refused_at_its_line(tmp_path):
    text = two_spheres(300.0, 450.0).replace("pair_style granular/soften", "pair_style granular").replace(
        PAIR_COEFF, PAIR_COEFF.replace("zohdi 1e7 0.1 2.0", "hertz/material 1e7 0.1 0.3"))
    status, summary, _ = run_script(tmp_path, text)
    line = text.splitlines().index("pair_style granular") + 1
    assert status == 2
    assert summary["exit"].startswith(f"{tmp_path / 'in.test'}:{line}:")
    assert "use pair_style granular/soften" in summary["exit"]
    assert summary["lammps_steps"] == 0


def test_plain_wall_is_refused_at_its_line(tmp_path):
    text = two_spheres(300.0, 450.0, extra=f"fix floor all wall/gran {PAIR_COEFF.replace('zohdi 1e7 0.1 2.0', 'hertz/material 1e7 0.1 0.3')} xplane -0.5 NULL")
    status, summary, _ = run_script(tmp_path, text)
    line = next(k for k, l in enumerate(text.splitlines(), 1) if l.startswith("fix floor"))
    assert status == 2
    assert summary["exit"].startswith(f"{tmp_path / 'in.test'}:{line}:")
    assert "wall/gran/soften" in summary["exit"]


def test_softening_without_temperature_names_sinter_thermal(tmp_path):
    text = "\n".join(l for l in two_spheres(300.0, 450.0).splitlines()
                     if not l.startswith(("fix heat", "set atom 2 d_temperature")))
    status, summary, _ = run_script(tmp_path, text)
    line = next(k for k, l in enumerate(text.splitlines(), 1) if l.startswith("fix soft"))
    assert status == 2
    assert summary["exit"].startswith(f"{tmp_path / 'in.test'}:{line}:")
    assert "needs temperature" in summary["exit"] and "sinter/thermal" in summary["exit"]


@pytest.mark.parametrize("args, message", [
    ("law zohdi kmin_ratio 0.1", "needs theta_star"),
    ("law zohdi theta_star 500 kmin_ratio 0", "kmin_ratio must be > 0"),
    ("law table 300 1.0 600 0.0", "(0, 1]"),
    ("law table 600 1.0 300 0.5", "increasing"),
    ("type 2", "followed by 'law"),
    ("law arrhenius theta_ref 400", "needs activation"),
])
def test_bad_law_is_a_script_error(tmp_path, args, message):
    text = two_spheres(300.0, 450.0).replace(
        f"law zohdi theta_star {THETA_STAR} kmin_ratio {KMIN_RATIO}", args)
    status, summary, _ = run_script(tmp_path, text)
    assert status == 2
    assert message in summary["exit"]


def test_laws_per_type_are_vectorised_and_floored():
    from coupler.errors import Where
    from fixes.fix_soften import SoftenFix

    fx = SoftenFix("soft", "all", "law zohdi theta_star 500 type 2 law table 300 1.0 700 0.2 "
                   "type 3* law arrhenius theta_ref 400 activation 2000 kmin_ratio 0.05".split(), Where("t", 1))
    laws = fx.law_table(4)
    fx._distinct_laws = list({id(l): l for l in laws[1:]}.values())
    fx._law_index = [0] + [fx._distinct_laws.index(l) for l in laws[1:]]
    theta = np.array([250.0, 499.0, 500.0, 900.0, 300.0, 500.0, 800.0, 300.0, 500.0, 1e4, 0.0])
    kinds = np.array([1, 1, 1, 1, 2, 2, 2, 3, 4, 4, 1])
    s = fx.factor(theta, kinds)
    expected = [0.5, 0.01, 0.01, 0.01, 1.0, 0.6, 0.2, 1.0, math.exp(2000 * (1 / 500 - 1 / 400)), 0.05, 1.0]
    np.testing.assert_allclose(s, expected, rtol=1e-15)
    assert (s > 0).all() and (s <= 1).all()


def test_kink_and_floor_do_not_stall_the_stagger(tmp_path):
    """Conduction drives the two spheres to 495 K, where the paper's law meets its floor
    (1 - 495/500 = K_min/K_0): the hot sphere comes down through the kink, the cold one climbs
    to it, and the factors change every iteration, so the mechanics re-runs inside each window."""
    theta_kink = THETA_STAR * (1 - KMIN_RATIO)
    text = two_spheres(550.0, 2 * theta_kink - 550.0, steps=600, conductivity=100.0, capacity=0.1)
    status, summary, _ = run_script(tmp_path, text)
    assert status == 0, summary["exit"]
    rows = coupling_rows(tmp_path / "out")
    settings = summary["stagger"] if "stagger" in summary else {"tol_r": 5e-4, "tol_theta": 5e-4}
    z = [max(float(r["err_r"]) / settings["tol_r"], float(r["err_theta"]) / settings["tol_theta"]) for r in rows]
    assert max(z) <= 1.0
    assert summary["rejections"] == 0
    # a window that needs a third iteration re-ran its mechanics at the second (an unchanged
    # input skips the re-run, and then iteration 2 reproduces iteration 1 and is accepted)
    assert summary["iterations"] > 2 * summary["coupling_steps"]
    final = final_positions(tmp_path / "out")
    # equal masses and capacities: both end at the mean, on the kink (conduction time ~0.16 s)
    np.testing.assert_allclose(final[:, 4], theta_kink, rtol=1e-6)


def test_only_the_fix_group_softens(tmp_path):
    """fix soft upper ...: the lower sphere keeps s = 1 although it is as hot as the upper one."""
    text = two_spheres(450.0, 450.0).replace("fix soft all sinter/soften", "fix soft upper sinter/soften")
    status, summary, _ = run_script(tmp_path, text)
    assert status == 0, summary["exit"]
    final = final_positions(tmp_path / "out")
    s_upper = factor(450.0)
    np.testing.assert_array_equal(final[:, 5], [1.0, s_upper])
    delta = 2 * R - (final[1, 1] - final[0, 1])
    assert delta == pytest.approx(settled_overlap(pair_force, 2 * s_upper / (1 + s_upper)), rel=SETTLED_RTOL)
