"""lammps_inputs/in.sps, a full SPS cycle (issue 19), reduced in time: load to 50 MPa, heat under
the PID with the pulsed supply, hold, cool, unload, then the process record drawn from its
coupling.csv. Checked per accepted window: the supply within its compliance limits, the press
within 5% of its set force over the hold (the issue's band), the phases in order.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from coupler.coupling_csv import read_coupling_rows

SCENE = Path(__file__).resolve().parents[1] / "lammps_inputs" / "in.sps"
MAX_CURRENT, MAX_VOLTAGE = 10000.0, 1.0   # in.sps's supply limits


def test_reduced_cycle_and_its_record(tmp_path):
    from coupler.post.dumps import read_coupling
    from coupler.post.figures import has_process_record, process_record
    from coupler.runner import Runner

    out = tmp_path / "sps"
    variables = [["N", "40"], ["T_hold", "360"], ["t_load", "1.5"], ["t_hold", "0.2"], ["t_cool", "0.2"],
                 ["t_unload", "0.6"]]
    assert Runner(SCENE, out, quiet=True, variables=variables).execute() == 0
    summary = json.loads((out / "summary.json").read_text())
    assert [p["name"] for p in summary["phases"]] == ["load", "heat", "hold", "cool", "unload"]
    rows = read_coupling_rows(out / "coupling.csv")
    col = lambda name: np.array([float(r[name]) for r in rows])  # noqa: E731
    assert np.all(np.abs(col("supply_current")) <= MAX_CURRENT * (1 + 1e-12))
    assert np.all(np.abs(col("supply_voltage")) <= MAX_VOLTAGE * (1 + 1e-12))
    assert col("supply_current").max() > 0 and set(col("supply_on")) == {0.0, 1.0}
    start = {p["name"]: p["time"] for p in summary["phases"]}
    t = col("time")
    hold = (t > start["hold"]) & (t <= start["cool"])
    ratio = col("press_force")[hold] / col("press_target")[hold]
    assert np.all(np.abs(ratio - 1) <= 0.05), (ratio.min(), ratio.max())
    assert col("press_force")[-1] == 0.0 and col("press_displacement")[-1] < col("press_displacement").max()
    # the lumped balance on the real scene: the powder's heat input (its energy, to sinter/thermal's
    # own residual) plus the tooling's = electrical work - radiated heat
    assert abs(summary["energy_residual"]) < 1e-9
    assert summary["heat_in"] + summary["tooling_energy"] == \
        pytest.approx(summary["supply_energy"] - summary["tooling_radiated"], rel=1e-9)
    from coupler.post.process import process_summary

    numbers = process_summary(out)
    assert 0.5 < numbers["powder_current_share"] <= 1.0   # a conducting powder carries most of it
    coupling = read_coupling(out)
    assert has_process_record(coupling)
    png = process_record(out, coupling, summary)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
