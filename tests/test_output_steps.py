"""Output steps and time as LAMMPS has them (issue 18, item 6): a coupled run keeps the script's
timestep, builds its windows from whole steps of it, and lands every dump, fix print and thermo
line on multiples of its N, as lmp does on the same script without the sinter lines; the dump
header is LAMMPS's (ITEM: UNITS once, ITEM: TIME in every frame with dump_modify time/units yes)."""
from __future__ import annotations

import json
import re

import numpy as np
import pytest

from conftest import granular_lines, run_lmp
from coupler.coupling.controller import WindowController
from coupler.coupling_csv import read_coupling_table

THERMAL = "fix heat all sinter/thermal temperature 300 capacity 800 conductivity 20"
TIMESTEP = 1.0526e-4   # not a divisor of the window: the old code made it 1e-4


def scene(tmp_path, coupled: bool, dump_every: int = 7, print_every: int = 5, steps: int = 60):
    lines = [line for line in granular_lines(n=30) if not line.startswith(("timestep", "thermo"))]
    lines += [f"timestep {TIMESTEP!r}", "thermo 11"]
    if coupled:
        lines += [THERMAL, "sinter/stagger dt 5e-4 dt_max 5e-4"]
    lines += [f"dump d all custom {dump_every} dump.steps.lammpstrj id x y z radius",
              "dump_modify d time yes units yes",
              f'fix p all print {print_every} "$(step) $(time:%.17g)" file print.txt screen no',
              f"run {steps}", f"run {steps // 2}"]
    script = tmp_path / ("in.coupled" if coupled else "in.plain")
    script.write_text("\n".join(lines) + "\n")
    return script


def frames(path):
    text = path.read_text()
    steps = [int(s) for s in re.findall(r"ITEM: TIMESTEP\n(\d+)", text)]
    times = [float(t) for t in re.findall(r"ITEM: TIME\n(\S+)", text)]
    return steps, times, text.count("ITEM: UNITS")


def test_window_steps_are_whole_timesteps_landing_on_output():
    steps = WindowController.steps
    assert steps(5e-4, TIMESTEP) == (4, 4 * TIMESTEP, TIMESTEP)      # floor: never a shorter step
    assert steps(5e-4, TIMESTEP, to_output=3) == (3, 3 * TIMESTEP, TIMESTEP)
    assert steps(5e-4, TIMESTEP, to_output=5) == (3, 3 * TIMESTEP, TIMESTEP)   # 3 + 2, not 4 + 1
    assert steps(21 * TIMESTEP, TIMESTEP, to_output=100)[0] == 20              # 5 x 20, not 4 x 21 + 16
    assert steps(4 * TIMESTEP * (1 - 1e-15), TIMESTEP) == (4, 4 * TIMESTEP, TIMESTEP)   # round-off
    assert steps(0.5 * TIMESTEP, TIMESTEP, to_output=7) == (1, 0.5 * TIMESTEP, 0.5 * TIMESTEP)


def test_coupled_output_steps_and_time_equal_lmp(tmp_path):
    from coupler.runner import Runner

    (tmp_path / "lmp").mkdir()
    proc = run_lmp(scene(tmp_path, coupled=False), cwd=tmp_path / "lmp")
    assert proc.returncode == 0, proc.stderr
    status = Runner(scene(tmp_path, coupled=True), tmp_path / "out", quiet=True).execute()
    assert status == 0
    lmp_steps, lmp_times, lmp_units = frames(tmp_path / "lmp" / "dump.steps.lammpstrj")
    steps, times, units = frames(tmp_path / "out" / "dump.steps.lammpstrj")
    assert steps == lmp_steps == [s for s in range(0, 91) if s % 7 == 0]
    assert lmp_units == units == 1            # as LAMMPS writes it: once, in the first frame
    # the time of a frame is step * timestep (the timestep is the script's, kept); both runs
    # accumulate it the same way, to round-off
    np.testing.assert_allclose(times, lmp_times, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(times, np.array(steps) * TIMESTEP, rtol=1e-12)
    printed = np.loadtxt(tmp_path / "out" / "print.txt", comments="#", ndmin=2)
    lmp_printed = np.loadtxt(tmp_path / "lmp" / "print.txt", comments="#", ndmin=2)
    assert printed[:, 0].tolist() == lmp_printed[:, 0].tolist()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["lammps_steps"] == 90
    # the coupling windows: whole steps of the timestep (4 = floor(5e-4 / 1.0526e-4)), cut short
    # to land on the outputs' steps
    table = read_coupling_table(tmp_path / "out" / "coupling.csv")
    np.testing.assert_allclose(table["dt"] / TIMESTEP, np.round(table["dt"] / TIMESTEP), rtol=1e-9)
    assert np.max(np.round(table["dt"] / TIMESTEP)) == 4
    assert set(lmp_printed[:, 0].astype(int)) <= set(table["step"].astype(int)) | {0}
