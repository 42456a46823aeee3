"""``sinter/stagger exact_repeat yes`` (the default): an iteration whose pass would repeat the one
before is inferred, not run, and so is the rest of a window whose iterations alternate bitwise
between two states (an exact 2-cycle that never reaches TOL: rejected at K_d all the same;
coupler/coupling/loop.py).

The reduced default scene (60 spheres, short phases, compacted to 70% so that no bond rupture
turns the round-off of a re-run into a different trajectory) runs twice, with the shortcut and
with every pass of Algorithm 1 run (`-var stagger_exact_repeat no`). The claim: an inferred
iteration is what the paper's iteration would have computed -- LAMMPS would repeat the pass
bitwise (same state, same stiffness factors and bonds), the heat solve starts from the accepted
state and its explicit predictor, so it reproduces its answer bitwise too. Hence every window
is accepted at the same K with the same errors and dt, and the end states agree per atom id:
positions and velocities exactly, the fields to FIELD_RTOL (the thermal solve's rtol, 1e-12,
with a margin: the solve is deterministic and the values measured equal bitwise). Windows in
which the factors do change (particles heated by the 1000 K electrodes) run every pass in both.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from coupler.coupling_csv import read_coupling_rows

DEFAULT_SCENE = Path(__file__).resolve().parents[1] / "lammps_inputs" / "in.zohdi2014"
REDUCED = ("-var", "N", "60", "-var", "box_half_width", "0.3", "-var", "pour_time", "0.3", "-var", "hold_time",
           "0.05", "-var", "release_time", "0.1", "-var", "target_fraction", "0.7")
FIELD_RTOL = 1e-10   # the thermal PCG's rtol is 1e-12 (fixes/local_solves.py); measured: bitwise equal
FIELDS = ("d_temperature", "d_current", "d_joule", "d_stiffness")


def sinter_run(out: Path, *args) -> Path:
    done = subprocess.run([sys.executable, "-m", "coupler", "run", str(DEFAULT_SCENE), "--out", str(out), "--quiet",
                           *REDUCED, *args], capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, OMP_NUM_THREADS="1"))
    assert done.returncode == 0, done.stderr[-3000:]
    return out


def snapshot(folder: Path, phase: str) -> dict:
    """A write_dump snapshot by column name, rows sorted by atom id."""
    lines = (folder / f"snapshot.end_{phase}.lammpstrj").read_text().splitlines()
    start = next(k for k, line in enumerate(lines) if line.startswith("ITEM: ATOMS"))
    names = lines[start].split()[2:]
    values = np.array([[float(v) for v in line.split()] for line in lines[start + 1:] if line.strip()])
    values = values[np.argsort(values[:, names.index("id")])]
    return {name: values[:, k] for k, name in enumerate(names)}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("exact_repeat")
    return sinter_run(base / "yes"), sinter_run(base / "no", "-var", "stagger_exact_repeat", "no")


def test_inferred_iterations_change_nothing(runs):
    yes, no = runs
    rows_yes = read_coupling_rows(yes / "coupling.csv")
    rows_no = read_coupling_rows(no / "coupling.csv")
    s_yes = json.loads((yes / "summary.json").read_text())
    s_no = json.loads((no / "summary.json").read_text())
    assert s_yes["stagger"]["exact_repeat"] is True and s_no["stagger"]["exact_repeat"] is False
    # the shortcut was taken, and only with it
    inferred = [r for r in rows_yes if r["inferred"] == "1"]
    # the tail of a rejected window caught in an exact 2-cycle was inferred too (this scene's one
    # rejection: iterations 7-10 repeat 5 and 6), and the rejection happened all the same
    cycles = s_yes["cycle_inferred_iterations"]
    assert cycles > 0 and s_no["cycle_inferred_iterations"] == 0
    assert s_yes["rejections"] == s_no["rejections"] >= 1 and s_yes["iterations"] == s_no["iterations"]
    assert len(inferred) == s_yes["inferred_iterations"] - cycles > 0
    assert s_no["inferred_iterations"] == 0 and all(r["inferred"] == "0" for r in rows_no)
    assert s_yes["lammps_passes"] == s_no["lammps_passes"] - s_yes["inferred_iterations"]
    assert s_no["lammps_passes"] == s_no["iterations"]   # every iteration ran its pass
    # the same windows, accepted at the same K with the same errors, dt and measures
    assert len(rows_yes) == len(rows_no)
    for a, b in zip(rows_yes, rows_no):
        assert {k: v for k, v in a.items() if k not in ("passes", "inferred")} == \
               {k: v for k, v in b.items() if k not in ("passes", "inferred")}
    # an inferred iteration is the window's last one: one pass fewer than iterations
    assert all(int(r["passes"]) == int(r["iterations"]) - 1 for r in inferred)
    # windows whose stiffness factors changed between iterations ran every pass with the shortcut on
    changed = [r for r in rows_yes if r["inferred"] == "0" and int(r["iterations"]) >= 2]
    assert changed and all(int(r["passes"]) == int(r["iterations"]) for r in changed)
    assert any(float(r["theta_max"]) > 300.0 for r in changed)
    # per atom id, at the end of every phase
    for phase in ("pour", "compact", "hold", "release"):
        a, b = snapshot(yes, phase), snapshot(no, phase)
        np.testing.assert_array_equal(a["id"], b["id"])
        for name in ("x", "y", "z", "vx", "vy", "vz"):
            np.testing.assert_array_equal(a[name], b[name], err_msg=f"{phase} {name}")
        for name in FIELDS:
            scale = max(float(np.abs(b[name]).max()), 1e-300)
            assert np.abs(a[name] - b[name]).max() <= FIELD_RTOL * scale, f"{phase} {name}"
