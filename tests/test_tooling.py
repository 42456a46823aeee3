"""sinter/tooling: the die and punches as lumped elements (issue 19, item 3), on the lattice bed of
in.supply_column with graphite-like punches in series and a die in parallel
(tests/scenes/in.tooling_column). The powder's resistance is the closed form of test_supply.py.

- the parallel-resistor split against the hand computation, to 1e-12 (the same R_powder in both:
  the run's; R_powder itself against its closed form to the solver's 1e-9);
- the lumped heat balance: powder + tooling energy = electrical work - radiated heat, to 1e-9 of
  the electrical work (the powder's energy from its temperatures, sum m c (theta - theta0)).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from fixes.tooling import Element, parallel_split, solve_circuit
from test_supply import NX, NZ, RADIUS, RESISTANCE, SOLVER
from coupler.coupling_csv import read_coupling_rows

SCENE = Path(__file__).parent / "scenes" / "in.tooling_column"
R_PUNCH = 1e-5 * 0.01 / 1e-4      # rho L / A of each punch (ohm)
R_DIE = 1e-5 * 0.01 / 2e-5


def run(tmp_path, **variables):
    from coupler.runner import Runner

    out = tmp_path / "out"
    status = Runner(SCENE, out, quiet=True, variables=[[k, str(v)] for k, v in variables.items()]).execute()
    assert status == 0
    return read_coupling_rows(out / "coupling.csv"), json.loads((out / "summary.json").read_text())


def test_parallel_split_is_the_hand_computation(tmp_path):
    rows, _ = run(tmp_path)
    last = rows[-1]
    r_powder = float(last["tool_resistance_powder"])
    assert r_powder == pytest.approx(RESISTANCE, rel=SOLVER)
    current = float(last["supply_current"])
    assert float(last["tool_current_powder"]) == pytest.approx(current * R_DIE / (r_powder + R_DIE), rel=1e-12)
    assert float(last["tool_current_die"]) == pytest.approx(current * r_powder / (r_powder + R_DIE), rel=1e-12)
    r_total = 2 * R_PUNCH + r_powder * R_DIE / (r_powder + R_DIE)
    assert float(last["tool_resistance_total"]) == pytest.approx(r_total, rel=1e-12)
    assert float(last["supply_voltage"]) == pytest.approx(current * r_total, rel=1e-12)
    # the electric fix carries the powder's share: the bed's mean particle current is its column's
    assert float(last["current_mean"]) == pytest.approx(float(last["tool_current_powder"]) / NX ** 2, rel=SOLVER)


def test_lumped_heat_balance(tmp_path):
    rows, summary = run(tmp_path, time=0.1)
    mass = 8000 * 4.0 / 3.0 * math.pi * RADIUS ** 3
    n = NX * NX * NZ
    powder = n * mass * 400.0 * (float(rows[-1]["theta_mean"]) - 300.0)
    tooling = summary["tooling_energy"]
    work, radiated = summary["supply_energy"], summary["tooling_radiated"]
    assert radiated > 0 and summary["tooling_heat_to_powder"] > 0
    assert powder + tooling == pytest.approx(work - radiated, rel=1e-9)


def test_insulating_powder_sends_the_current_through_the_die(tmp_path):
    rows, summary = run(tmp_path, sigma=1e-6)
    last = rows[-1]
    assert float(last["tool_current_die"]) / float(last["supply_current"]) > 1 - 1e-6
    assert float(last["tool_T_die"]) > float(last["theta_max"])   # the die is what heats


def test_circuit_kernel_limits():
    die = Element("d", "die", None, 1.0, 300.0, 1.0, 1.0, resistivity=2.0)
    punch = Element("p", "anode", None, 1.0, 300.0, 1.0, 1.0, resistivity=1.0)
    open_powder = solve_circuit([die, punch], 3.0, math.inf)
    assert (open_powder.current_powder, open_powder.current_die) == (0.0, 3.0)
    assert open_powder.r_total == 3.0 and open_powder.joule == {"d": 18.0, "p": 9.0}
    assert parallel_split(1.0, 1.0, math.inf) == (1.0, 0.0)
    no_path = solve_circuit([punch], 3.0, math.inf)
    assert no_path.current == 0.0 and no_path.joule == {"p": 0.0}


def test_electrode_film_adds_in_series(tmp_path):
    """``film RF``: each column's two electrode contacts get RF / (pi a^2) in series."""
    film = 1e-9   # ohm m^2
    rows, _ = run(tmp_path, film_option=f"film {film}", time=0.002)
    a = RADIUS * math.sqrt(2 * 0.01 - 0.01 ** 2)
    g = 2 * 1e6 * a
    column = (NZ - 1) / g + 2 * (1 / g + film / (math.pi * a * a))
    assert float(rows[-1]["tool_resistance_powder"]) == pytest.approx(column / NX ** 2, rel=SOLVER)
