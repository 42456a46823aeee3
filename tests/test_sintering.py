"""Material library (fixes/materials) and the grain-boundary-diffusion sintering law
(fixes/sintering.py, fix sinter/neck) on two real LAMMPS spheres.

Tolerances: the exponent of a ~ t^n is measured from the accepted windows of a LAMMPS run
(backward Euler per window, 0.5 s windows) and compared with Coble's 1/6 within the issue's 5%;
the driving force grows by ~2% over the fitted range (its a sin(psi/2) term), which is part of
what that 5% absorbs. The Arrhenius ratio is a property of the law's arithmetic: 1e-9.
"""
from __future__ import annotations

import json
import math
import pathlib
import re

import numpy as np
import pytest

from conftest import REPO, run_sinter
from fixes.materials import UNITS, MaterialError, available, load
from fixes.sintering import GAS_CONSTANT, NeckLaw
from coupler.coupling_csv import read_coupling_rows

SCENE = REPO / "tests" / "scenes" / "in.neck_pair"


def run_pair(tmp_path, **variables):
    from coupler.runner import Runner

    out = tmp_path / "out"
    runner = Runner(SCENE, out, [[k, str(v)] for k, v in variables.items()], quiet=True)
    assert runner.execute() == 0
    rows = read_coupling_rows(out / "coupling.csv")
    t = np.array([float(r["time"]) for r in rows])
    neck = np.array([float(r["neck_max"]) for r in rows])
    dist = np.loadtxt(out / "dist.txt")
    return t, neck, dist


# ---- materials ------------------------------------------------------------------------------
def test_shipped_materials_carry_every_property_with_its_source():
    assert {"copper", "nickel", "alumina", "graphite"} <= set(available())
    for name in ("copper", "nickel", "alumina", "graphite"):
        m = load(name)
        for prop in ("density", "thermal_conductivity", "heat_capacity", "electrical_resistivity",
                     "youngs_modulus", "poisson_ratio"):
            assert m.has(prop) and m.source(prop) and m.data[prop]["unit"] == UNITS[prop]
        assert m.has("melting_temperature") or m.has("decomposition_temperature")
        if name != "graphite":   # tooling does not sinter
            NeckLaw.from_material(m)
    cu = load("copper")
    # Incropera Table A.1 copper: k(600 K) = 379, cp(800 K) = 433; linear in between
    assert cu.at("thermal_conductivity", 600.0) == 379.0
    assert cu.at("heat_capacity", 700.0) == pytest.approx(0.5 * (417 + 433))


def test_user_material_files_and_errors(tmp_path, monkeypatch):
    good = json.loads((REPO / "fixes" / "materials" / "copper.json").read_text())
    good["name"] = "mycopper"
    (tmp_path / "mycopper.json").write_text(json.dumps(good))
    monkeypatch.setenv("SINTER_MATERIALS", str(tmp_path))
    assert "mycopper" in available() and load("mycopper").value("density") == 8933.0
    assert load(str(tmp_path / "mycopper.json")).name == "mycopper"
    for breakage, message in ((("density", "unit", "g/cm^3"), "unit must be 'kg/m^3'"),
                              (("density", "source", ""), "needs its source"),
                              (("heat_capacity", "T", [300, 200, 400, 500, 600, 700, 800, 900]), "strictly increasing")):
        bad = json.loads(json.dumps(good))
        prop, key, value = breakage
        bad[prop][key] = value
        path = tmp_path / "bad.json"
        path.write_text(json.dumps(bad))
        with pytest.raises(MaterialError, match=re.escape(message)):
            load(str(path))
    with pytest.raises(MaterialError, match="unknown material 'unobtainium'"):
        load("unobtainium")


def test_unknown_material_is_a_script_error(tmp_path):
    script = tmp_path / "in.bad"
    script.write_text(SCENE.read_text().replace("material copper", "material unobtainium"))
    proc = run_sinter(script, "--out", tmp_path / "out", "--quiet")
    assert proc.returncode == 2
    line = next(n for n, text in enumerate(script.read_text().splitlines(), 1) if "unobtainium" in text)
    assert f"{script.name}:{line}: fix neck sinter/neck: unknown material 'unobtainium'" in proc.stderr
    assert "Traceback" not in proc.stderr


# ---- the law --------------------------------------------------------------------------------
def test_rate_ratio_between_temperatures_is_arrhenius():
    """At equal neck and force the approach rate F/eta_N scales with Delta_b(T): the Arrhenius
    factor exp(Q/R (1/T1 - 1/T2)) times T1/T2 (the mobility Omega/(k_B T))."""
    law = NeckLaw.from_material(load("copper"))
    a = np.array([1e-7, 1e-6, 5e-6])
    for t1, t2 in ((900.0, 1200.0), (700.0, 1300.0)):
        ratio = law.viscosity(a, t1) / law.viscosity(a, t2)
        expected = (t1 / t2) * math.exp(law.activation_energy / GAS_CONSTANT * (1.0 / t1 - 1.0 / t2))
        np.testing.assert_allclose(ratio, expected, rtol=1e-9)
        # the Arrhenius factor alone, in the diffusivity
        arrhenius = (law.diffusion_parameter(t2) * t2) / (law.diffusion_parameter(t1) * t1)
        assert arrhenius == pytest.approx(math.exp(law.activation_energy / GAS_CONSTANT * (1 / t1 - 1 / t2)), rel=1e-9)


def test_two_spheres_neck_grows_as_t_to_the_sixth(tmp_path):
    """Grain-boundary regime (Coble): a^6 ~ t. Fit of log a over log t from 2 to 64 s at 900 K,
    and the amplitude against the law integrated exactly (da/dt = 16 R* Delta F_s(a) / (pi a^5))."""
    t, neck, _ = run_pair(tmp_path, T=900, steps=12800)
    fit = (t >= 2.0) & (t <= 64.0)
    slope = np.polyfit(np.log(t[fit]), np.log(neck[fit]), 1)[0]
    assert abs(6.0 * slope - 1.0) < 0.05, slope
    law = NeckLaw.from_material(load("copper"))
    R, r_star = 20e-6, 10e-6
    from scipy.integrate import solve_ivp

    rate = lambda _, a: 16 * r_star * law.diffusion_parameter(900.0) * law.driving_force(a, R) / (np.pi * a**5)
    a0 = (96 * r_star * law.diffusion_parameter(900.0) * law.driving_force(0.0, R) * 1e-3 / np.pi) ** (1 / 6)
    exact = solve_ivp(rate, (1e-3, 64.0), [a0], rtol=1e-10, atol=1e-20).y[0, -1] / R
    assert neck[t <= 64.0][-1] == pytest.approx(exact, rel=0.03)


def test_densification_stops_at_the_equilibrium_neck(tmp_path):
    """psi = 40 deg: a_eq = R sin(20 deg). Starting at a = 0.3 R (faster diffusion, 1200 K; the
    spheres placed at the overlap of that neck, a^2/(4 R*), plus the spring's F_s/k_n) the neck
    reaches a_eq and stays there exactly; the centre distance then stops changing."""
    gap = (0.3 * 20e-6) ** 2 / (4 * 10e-6) + 3.8e-9
    t, neck, dist = run_pair(tmp_path, T=1200, steps=12000, k=1e4, rho=7.5e13, gap=gap,
                             extra="dihedral 40 diffusion 5e-12 neck_initial 0.3")
    a_eq = math.sin(math.radians(20.0))
    assert neck.max() == pytest.approx(a_eq, rel=1e-12)
    reached = t[np.argmax(neck >= a_eq * (1 - 1e-12))]
    assert 30.0 < reached < 58.0   # not at once: the law's own time to equilibrium (~45 s)
    # monotone once the mass-scaled mechanics has settled (its first 0.07 s period rings)
    assert np.all(np.diff(neck[t > 1.0]) >= -1e-15)
    late = dist[dist[:, 0] > reached + 2.0, 1]
    early = dist[(dist[:, 0] > 10.0) & (dist[:, 0] < 20.0), 1]
    assert np.ptp(late) < 1e-6 * np.ptp(early) + 1e-16


def test_electric_fix_takes_materials_per_type():
    """sinter/electric material copper graphite: sigma = 1/rho_e(theta) per type (Matula/CRC
    copper table: 1.725e-8 ohm m at 300 K, 6.858e-8 at 1000 K; linear in between)."""
    from types import SimpleNamespace

    from coupler.script import Where
    from fixes.fix_electric import ElectricFix

    fx = ElectricFix("cur", "all", "model kirchhoff anode a cathode c voltage 1 material copper graphite".split(),
                     Where("in.x", 1))
    graph = SimpleNamespace(n=3, type=np.array([1, 2, 1]))
    sigma = fx.conductivity(graph, np.array([300.0, 300.0, 650.0]))
    np.testing.assert_allclose(sigma, [1 / 1.725e-8, 1 / 1.3e-5, 1 / (0.5 * (3.792e-8 + 4.514e-8))], rtol=1e-12)
    from coupler.script import ScriptError

    with pytest.raises(ScriptError, match="either material or sigma"):
        ElectricFix("cur", "all", "model kirchhoff anode a cathode c voltage 1 material copper sigma 1".split(),
                    Where("in.x", 1))


def test_sps_copper_scene_is_quasi_static_and_densifies_by_its_necks(tmp_path):
    """lammps_inputs/in.sps_copper, reduced (300 particles, 60 s of cold pressing, 10 K/s to
    1173 K, 150 s hold; ~13 s CPU). It runs to the end with the necks at the programme's temperature; the
    quasi-static check of the issue holds (kinetic / elastic energy < 1e-2 over the whole heating
    programme, as summary.json reports it); the bed densifies while heated, and by the necks:
    for an affine deformation of an isotropic contact fabric the volumetric strain is three times
    the mean contact shortening, so Delta rho / rho = 3 Delta <delta_s / (R_i + R_j)>. Tolerance
    30%: die pressing makes the fabric anisotropic (contacts preferentially along the press axis,
    where the die lets the bed shrink) and the bed rearranges non-affinely (measured: 7.8% against
    8.6%). A bed whose shrinkage is not the necks' approach fails both checks: with the unstable
    tangential damping this scene had before (x_t = 1 at the 10 ms step, docs/sintering.md) the
    same run gives kinetic / elastic 0.024 and 4.6% measured against 9.5% from the necks."""
    from coupler.runner import Runner
    from coupler.sps import densification

    out = tmp_path / "out"
    variables = [["N", "300"], ["t0", "60"], ["rate", "10"], ["T_hold", "1173"], ["t_hold", "150"]]
    assert Runner(REPO / "lammps_inputs" / "in.sps_copper", out, variables, quiet=True).execute() == 0
    rows = read_coupling_rows(out / "coupling.csv")
    t = np.array([float(r["time"]) for r in rows])
    temperature = np.array([float(r["neck_temperature"]) for r in rows])
    programme = np.clip(300.0 + 10.0 * (t - 60.0), 300.0, 1173.0)
    np.testing.assert_allclose(temperature, programme, rtol=1e-12)
    assert t[-1] == pytest.approx(60.0 + 87.3 + 150.0)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["kinetic_over_elastic_from"] == 60.0
    assert summary["kinetic_over_elastic_max"] < 1e-2 and summary["quasi_static"] is True
    result = densification(out)   # the README's figure and numbers come from this
    assert (out / "densification.png").stat().st_size > 0
    assert result["densification_measured"] > 0.0
    assert result["densification_measured"] == pytest.approx(result["densification_from_necks"], rel=0.3)
    assert 300.0 < result["onset_temperature_K"] <= 1173.0
