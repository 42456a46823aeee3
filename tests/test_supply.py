"""sinter/supply: the SPS power supply (issue 19, item 2) on a static lattice bed whose resistance is
a closed form (tests/scenes/in.supply_column: 3 x 3 columns of 5 spheres, Holm contacts 2 sigma a in
series, the columns in parallel), so compliance, pulses, polarity, the PID and the energy meter are
checked against numbers computed by hand. Tolerances: 1e-9 relative where the solver (CG, tol 1e-10
and below) sits between the closed form and the run; 1e-12 for pure bookkeeping.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fixes.supply import CURRENT_LIMIT, NO_LIMIT, VOLTAGE_LIMIT, Pulse, TemperaturePID, comply
from coupler.coupling_csv import read_coupling_rows

SCENE = Path(__file__).parent / "scenes" / "in.supply_column"
RADIUS, STRAIN, SIGMA, NX, NZ = 1e-3, 0.01, 1e6, 3, 5
CONTACT_RADIUS = RADIUS * math.sqrt(2 * STRAIN - STRAIN ** 2)     # pair and wall: the same a
# nz - 1 pair contacts and two electrode contacts per column, nx^2 columns in parallel
RESISTANCE = (NZ + 1) / (2 * SIGMA * CONTACT_RADIUS) / NX ** 2
SOLVER = 1e-9   # the scenes' CG runs at rtol 1e-12 (tests/scenes/in.supply_column, in.tooling_column)


def run(tmp_path, supply: str, capsys=None, **variables):
    from coupler.runner import Runner

    out = tmp_path / "out"
    args = [["supply", supply]] + [[k, str(v)] for k, v in variables.items()]
    status = Runner(SCENE, out, quiet=True, variables=args).execute()
    assert status == 0
    rows = read_coupling_rows(out / "coupling.csv")
    return rows, json.loads((out / "summary.json").read_text())


def column(rows, name):
    return np.array([float(r[name]) if r[name] not in ("", "nan") else math.nan for r in rows])


def test_galvanostatic_within_compliance_is_the_closed_form(tmp_path):
    rows, _ = run(tmp_path, "current v_I max_voltage 1.0")
    assert column(rows, "supply_current") == pytest.approx(10.0, rel=1e-15)
    assert column(rows, "supply_voltage") == pytest.approx(10.0 * RESISTANCE, rel=SOLVER)
    assert column(rows, "supply_power") == pytest.approx(100.0 * RESISTANCE, rel=SOLVER)
    assert set(column(rows, "supply_limit")) == {NO_LIMIT}


def test_voltage_compliance_cuts_the_current(tmp_path):
    # 10 A would need 0.0236 V: the supply stops at 0.01 V and says so
    rows, summary = run(tmp_path, "current v_I max_voltage 0.01")
    assert column(rows, "supply_voltage") == pytest.approx(0.01, rel=SOLVER)
    assert column(rows, "supply_voltage").max() <= 0.01 * (1 + 1e-12)
    assert column(rows, "supply_current") == pytest.approx(0.01 / RESISTANCE, rel=SOLVER)
    assert set(column(rows, "supply_limit")) == {VOLTAGE_LIMIT}
    assert summary["supply_limited_windows"] == len(rows)


def test_current_compliance_of_a_potentiostat(tmp_path):
    rows, _ = run(tmp_path, "voltage v_V max_current 5.0", V_value=1.0)
    assert column(rows, "supply_current") == pytest.approx(5.0, rel=SOLVER)
    assert column(rows, "supply_voltage") == pytest.approx(5.0 * RESISTANCE, rel=SOLVER)
    assert set(column(rows, "supply_limit")) == {CURRENT_LIMIT}


def test_pulsed_dc_switches_at_the_edges(tmp_path):
    # 12 ms on / 2 ms off with 5 ms windows: the supply cuts windows at the edges
    rows, _ = run(tmp_path, "current v_I max_voltage 1.0 pulse 0.012 0.002", window=5e-3, time=0.056)
    end = column(rows, "time")
    on = column(rows, "supply_on")      # a row is the state at its time: on for the window from it
    phase = np.mod(end + 1e-12, 0.014)
    assert np.array_equal(on == 1, phase < 0.012)
    for edge in (0.012, 0.014, 0.026, 0.028, 0.040, 0.042, 0.054):
        assert np.min(np.abs(end - edge)) < 1e-12, f"no window ends at the edge {edge}"
    assert np.all(column(rows, "supply_current")[on == 0] == 0.0)
    assert np.all(column(rows, "supply_current")[on == 1] == 10.0)


def test_reversed_polarity_heats_the_same(tmp_path):
    plus, _ = run(tmp_path / "plus", "current v_I max_voltage 1.0 polarity v_S", S_value=1.0)
    minus, _ = run(tmp_path / "minus", "current v_I max_voltage 1.0 polarity v_S", S_value=-1.0)
    assert column(minus, "supply_current") == pytest.approx(-column(plus, "supply_current"), rel=1e-15)
    assert column(minus, "supply_voltage") == pytest.approx(-column(plus, "supply_voltage"), rel=1e-12)
    assert column(minus, "theta_max") == pytest.approx(column(plus, "theta_max"), rel=1e-12)


def test_energy_meter_equals_the_heat_the_particles_got(tmp_path):
    """Adiabatic bed, absorption 1: the supply's electrical energy (trapezoid of I V over the
    windows) is the thermal fix's heat input, and both are I^2 R t."""
    rows, summary = run(tmp_path, "current v_I max_voltage 1.0")
    t = float(rows[-1]["time"])
    assert summary["supply_energy"] == pytest.approx(summary["heat_in"], rel=1e-12)
    assert summary["supply_energy"] == pytest.approx(100.0 * RESISTANCE * t, rel=SOLVER)


def test_pid_follows_a_heating_programme(tmp_path):
    """Thermocouple on the middle layer, setpoint 300 K + 200 K/s: after the first 0.1 s (the
    integral learning the ~247 A the ramp needs) the sensor stays within 1% of the 60 K rise."""
    rows, _ = run(tmp_path, "current pid max_current 2000 sensor group middle setpoint v_Tset kp 50 ki 2000",
                  time=0.3, window=2e-3, T_value="300+200*time")
    t, sensor, setpoint = column(rows, "time"), column(rows, "supply_sensor"), column(rows, "supply_setpoint")
    late = t > 0.1
    error = np.abs(sensor[late] - setpoint[late])
    assert error.max() < 0.01 * 200 * 0.3, f"tracking error up to {error.max():.3g} K"
    assert column(rows, "supply_current").max() <= 2000.0


def test_absurd_supply_is_warned_about(tmp_path, capsys):
    run(tmp_path, "current v_I", I_value=1e5)
    err = capsys.readouterr().err
    assert err.count("heated at") == 1 and "warn_rate" in err


def test_zohdi_current_density_follows_a_variable(tmp_path):
    """Model zohdi: ``current v_J`` is the electrodes' J* (A/m^2). Both ends of every column at J*:
    eq 42 gives J* in every particle, so current_mean is the programme, window by window."""
    rows, _ = run(tmp_path, "current v_I", I_value="1e4*(1+time)",
                  electric_model="zohdi electrode top 0 electrode bottom 0 absorption 0.5")
    t = column(rows, "time")
    assert column(rows, "current_mean") == pytest.approx(1e4 * (1 + t), rel=SOLVER)
    assert column(rows, "supply_current") == pytest.approx(1e4 * (1 + t), rel=1e-12)


# ---- the kernels alone -----------------------------------------------------------------------
def test_comply_never_exceeds_either_limit():
    rng = np.random.default_rng(7)
    for _ in range(1000):
        mode = rng.choice(["current", "voltage"])
        command, r = rng.normal() * 10, 10 ** rng.uniform(-4, 2)
        imax, vmax = 10 ** rng.uniform(-1, 1), 10 ** rng.uniform(-1, 1)
        out, limit = comply(mode, command, r, imax, vmax)
        current, voltage = (out, out * r) if mode == "current" else (out / r, out)
        assert abs(current) <= imax * (1 + 1e-12) and abs(voltage) <= vmax * (1 + 1e-12)
        assert math.copysign(1, out) == math.copysign(1, command) or out == 0
        if limit == NO_LIMIT:
            assert out == command


def test_pulse_edges():
    p = Pulse(0.012, 0.002)
    assert p.is_on(0.0) and p.is_on(0.0119) and not p.is_on(0.012) and p.is_on(0.014 * 3)
    assert p.to_next_edge(0.005) == pytest.approx(0.007, abs=1e-15)
    assert p.to_next_edge(0.013) == pytest.approx(0.001, abs=1e-15)
    assert math.isinf(Pulse(1.0, 0.0).to_next_edge(3.0))


def test_pid_anti_windup_and_output_range():
    pid = TemperaturePID(kp=1.0, ki=10.0, kd=0.0, output_max=5.0)
    for _ in range(100):      # setpoint far above: saturated at 5, integral frozen
        assert pid.update(0.01, 1000.0, 300.0) == 5.0
    assert pid.state.integral == 0.0
    assert pid.update(0.01, 300.0, 400.0) == 0.0   # too hot: output 0 (a DC supply cannot cool)


def test_resumed_pid_run_is_bitwise_the_straight_one(tmp_path):
    import shutil

    from coupler.runner import Runner

    variables = [["supply", "current pid max_current 2000 sensor group middle setpoint v_Tset kp 50 ki 2000 "
                            "pulse 0.012 0.002"], ["time", "0.1"], ["window", "2e-3"], ["T_value", "300+200*time"]]
    straight = tmp_path / "straight"
    assert Runner(SCENE, straight, quiet=True, variables=variables, checkpoint_every=0.03).execute() == 0  # last at 0.09 s
    resumed = tmp_path / "resumed"
    shutil.copytree(straight, resumed)
    assert Runner(SCENE, resumed, quiet=True, variables=variables,
                  resume=str(resumed / "checkpoint.restart")).execute() == 0
    assert (resumed / "coupling.csv").read_bytes() == (straight / "coupling.csv").read_bytes()


def test_global_outputs_are_lammps_f_id(tmp_path):
    """f_psu[1], f_psu[2], f_psu[6] in a LAMMPS expression: the current, I R and the limit."""
    import re

    from coupler.runner import Runner

    script = tmp_path / "in.globals"
    text = SCENE.read_text() + 'print "GLOBAL $(f_psu[1]:%.17g) $(f_psu[2]:%.17g) $(f_psu[6])"\n'
    script.write_text(text.replace("../../lammps_inputs", str(SCENE.parents[2] / "lammps_inputs")))
    assert Runner(script, tmp_path / "out", quiet=True, variables=[["supply", "current v_I max_voltage 1.0"]],
                  ).execute() == 0
    found = re.findall(r"^GLOBAL (\S+) (\S+) (\S+)", (tmp_path / "out" / "log.lammps").read_text(), re.M)
    current, voltage, limit = (float(x) for x in found[-1])
    assert current == 10.0 and voltage == pytest.approx(10.0 * RESISTANCE, rel=SOLVER) and limit == 0.0
