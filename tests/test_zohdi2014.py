"""The paper's scene with its effects on, reduced (docs/model.md sec. 7; issues 3 and 6).

The reductions keep the bed as deep as the paper's (N particles in a cross-section scaled with N).
"""
from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fixes.fix_electric import RTOL_PER_TOL

SCENE = Path(__file__).resolve().parents[1] / "lammps_inputs" / "in.zohdi2014"


def run(out: Path, **variables) -> Path:
    args = []
    for name, value in variables.items():
        args += ["-var", name, str(value)]
    done = subprocess.run([sys.executable, "-m", "coupler", "run", str(SCENE), "--out", str(out), "--quiet",
                           *args], capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, OMP_NUM_THREADS="1"))
    assert done.returncode == 0, done.stderr
    return out


def table(out: Path) -> dict[str, np.ndarray]:
    rows = list(csv.DictReader(open(out / "coupling.csv")))
    return {k: np.array([float(r[k]) if r[k] != "" else np.nan for r in rows]) for k in rows[0]}


def phase_times(out: Path) -> dict[str, float]:
    return {p["name"]: p["time"] for p in json.loads((out / "summary.json").read_text())["phases"]}


def value_at(data, column, t):
    return data[column][np.argmin(np.abs(data["time"] - t))]


@pytest.fixture(scope="module")
def electric_run(tmp_path_factory):
    return run(tmp_path_factory.mktemp("electric") / "run", N=62, box_half_width=0.25, effects="electric",
               contact_law="hertz")


def test_temperature_follows_the_papers_three_phases(electric_run):
    """Fig. 9: the temperature rises in phase 1 (contact with the hot bottom electrode), rises
    further in phase 2 (Joule heating once the platen closes the circuit), and stops rising in
    phase 3 (the platen leaves: no current; only conduction)."""
    data, ph = table(electric_run), phase_times(electric_run)
    mean = data["theta_mean"]
    start = mean[0]
    end_pour = value_at(data, "theta_mean", ph["compact"])
    end_hold = value_at(data, "theta_mean", ph["release"])
    assert end_pour > start                      # phase 1
    assert end_hold > end_pour                   # phase 2
    no_current = (data["time"] > ph["release"]) & (data["current_mean"] == 0.0)
    assert no_current.any(), "the current never stopped after release"
    # J is updated after each accepted window (the paper's Algorithm 1), so the window in which
    # the circuit opened still heats; from the next one on there is conduction only
    after = mean[no_current][1:]
    assert len(after) > 10
    assert np.all(np.diff(after) <= 1e-9 * after[:-1])   # phase 3: no heating
    # the current is eq 42 between equal electrodes: J* on the whole closed circuit, else 0, to
    # the CG's tolerance (rtol auto: RTOL_PER_TOL times the scene's TOL 5e-4; J's error measured
    # below 0.3 rtol, fixes/fix_electric.py)
    assert np.nanmax(data["current_mean"]) <= 1.0e5 * (1 + RTOL_PER_TOL * 5e-4)


def test_volume_fraction_orders_the_phases(electric_run):
    data, ph = table(electric_run), phase_times(electric_run)
    poured = value_at(data, "volume_fraction", ph["compact"])
    lowest = value_at(data, "volume_fraction", ph["release"])
    final = data["volume_fraction"][-1]
    assert lowest > final > poured


def test_longer_hold_gives_less_springback(tmp_path):
    """Trend (a) of the paper: the longer the fully compressed state is held, the more the hot,
    softened compact bonds and relaxes, and the less it springs back on release. Springback =
    relative drop of the bulk volume fraction from the lowest platen position to the end.
    Measured (N = 250, 20 steps per contact time of the paper's law): hold 0.1 s -> 1.9%, hold
    1.0 s -> 0.74%. (With the earlier step sized from the Hertz fit, ~4 steps per contact time,
    it was 5.3% / 0.7% at 0.1 / 0.6 s; at the resolved step hold 0.6 s gives 2.2%, above 0.1 s.)"""
    springback = {}
    for hold in (0.1, 1.0):
        out = run(tmp_path / f"hold{hold}", N=250, box_half_width=0.5, hold_time=hold)
        data, ph = table(out), phase_times(out)
        lowest = value_at(data, "volume_fraction", ph["release"])
        springback[hold] = (lowest - data["volume_fraction"][-1]) / lowest
        assert data["bonds"][-1] > 0
    assert springback[1.0] < springback[0.1]


def test_full_scene_gives_the_same_answer_on_two_ranks(tmp_path):
    """The default scene with every effect (plugin contacts, softening, bonds across the rank
    boundary, current, heat) under mpirun -np 2 follows the 1-rank run: same windows, iterations,
    rejections and bonds, fields and volume fraction to round-off (DECOMPOSITION_RTOL)."""
    decomposition_rtol = 1e-9   # decomposition only reorders sums
    # the current's CG to 1e-12, not the default auto (1e-4 TOL = 5e-8): the rank counts are compared
    # per atom to 1e-9, so the solver's error must be far below that
    short = dict(N=62, box_half_width=0.25, pour_time=0.8, hold_time=0.1, release_time=0.05, current_rtol=1e-12)
    one = run(tmp_path / "one", **short)
    args = []
    for name, value in short.items():
        args += ["-var", name, str(value)]
    mpirun = Path(sys.executable).with_name("mpirun")
    done = subprocess.run([str(mpirun), "-np", "2", sys.executable, "-m", "coupler", "run", str(SCENE),
                           "--out", str(tmp_path / "two"), "--quiet", *args], capture_output=True, text=True,
                          timeout=600, env=dict(os.environ, OMP_NUM_THREADS="1"))
    assert done.returncode == 0, done.stderr
    s1, s2 = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("one", "two"))
    assert s2["ranks"] == 2
    for key in ("coupling_steps", "iterations", "rejections", "bonds"):
        assert s1[key] == s2[key], key
    a, b = table(one), table(tmp_path / "two")
    for column in ("theta_mean", "theta_max", "volume_fraction", "current_mean"):
        assert np.allclose(a[column], b[column], rtol=decomposition_rtol, atol=0.0), column
    # per atom id at the end of the compaction (current flowing) and of the hold (the softened
    # compact has shrunk away from the platen: the circuit is open): create_atoms random numbers
    # atoms rank by rank, the scene's reset_atoms sorts them by position, so an id is the same
    # particle on 1 and 2 ranks
    for phase in ("compact", "hold"):
        snap_one, snap_two = (read_dump(tmp_path / d / f"snapshot.end_{phase}.lammpstrj") for d in ("one", "two"))
        np.testing.assert_array_equal(snap_one["id"], snap_two["id"])
        for column in ("x", "y", "z"):
            np.testing.assert_allclose(snap_one[column], snap_two[column], rtol=0, atol=1e-9, err_msg=phase)  # m
        for column in ("d_temperature", "d_current", "d_stiffness"):
            np.testing.assert_allclose(snap_one[column], snap_two[column], rtol=decomposition_rtol, atol=0.0,
                                       err_msg=f"{phase} {column}")
        assert np.ptp(snap_one["d_temperature"]) > 0   # (every factor is at the floor by then: the
        # varying stiffness factor is compared per atom in tests/test_hard_cases.py, case 12b)
        if phase == "compact":
            assert snap_one["d_current"].max() > 0   # currents were compared

def sinter(out: Path, ranks: int, variables: dict, *flags: str) -> Path:
    """``sinter run`` of the scene on ``ranks`` MPI ranks (mpirun of the venv's mpich wheel)."""
    args = [a for name, value in variables.items() for a in ("-var", name, str(value))]
    command = [sys.executable, "-m", "coupler", "run", str(SCENE), "--out", str(out), "--quiet", *args, *flags]
    if ranks > 1:
        command = [str(Path(sys.executable).with_name("mpirun")), "-np", str(ranks)] + command
    done = subprocess.run(command, capture_output=True, text=True, timeout=600, env=dict(os.environ, OMP_NUM_THREADS="1"))
    assert done.returncode == 0, done.stderr
    return out


def test_hold_resumed_from_one_checkpoint_is_the_same_on_1_2_and_4_ranks(tmp_path):
    """Issue 16's "1 vs 2 vs 4 ranks agree per atom id (the default scene's hold 1e-9)", at a cost
    the suite can carry (4 ranks oversubscribed on 2 cores: ~40 ms per step of this 62-sphere bed
    against well under 1 ms on one rank, so the whole scene is out of reach): a
    1-rank run of the reduced default scene writes one checkpoint late in the compaction (the
    current flowing, the platen moving, bonds forming), goes on through a 0.02 s hold and ends;
    the same segment -- the last windows of the compaction, the whole hold (the current opens as
    the softened compact shrinks from the platen) and a one-step release -- is resumed from that
    checkpoint on 2 and 4 ranks (a checkpoint written on N ranks resumes on M). Every resumed
    window's decisions (iterations, rejections, bonds) must be the same as the 1-rank run's, and
    per atom id at the end of the compaction and of the hold positions to 1e-9 m and the fields
    to DECOMPOSITION_RTOL. The pour and most of the compaction are compared on 1 vs 2 ranks by
    the test above; a resume on the same rank count is bitwise the straight run
    (tests/test_reliability.py, tests/test_mpi_restart.py)."""
    decomposition_rtol = 1e-9   # decomposition only reorders sums
    # current_rtol: as in the test above (per-atom comparison to 1e-9 needs the CG at 1e-12)
    short = dict(N=62, box_half_width=0.25, pour_time=0.8, hold_time=0.02, release_time=0.001, current_rtol=1e-12)
    checkpoint = ["--checkpoint", "1.83"]   # s: once, inside the compaction (it ends at 1.8414 s)
    one = sinter(tmp_path / "one", 1, short, *checkpoint)
    s1 = json.loads((one / "summary.json").read_text())
    phases = phase_times(one)
    runs = {}
    for ranks in (2, 4):
        folder = tmp_path / f"ranks{ranks}"
        shutil.copytree(one, folder)   # the checkpoint and the outputs up to it, as a resume finds them
        runs[ranks] = sinter(folder, ranks, short, *checkpoint, "--resume")
    a = table(one)
    for ranks, folder in runs.items():
        s = json.loads((folder / "summary.json").read_text())
        assert s["ranks"] == ranks
        start = s["resumed_from"]["time"]
        assert phases["compact"] < start < phases["hold"] < phases["release"], (start, phases)
        for key in ("coupling_steps", "iterations", "rejections", "bonds"):
            assert s1[key] == s[key], (ranks, key)
        b = table(folder)
        resumed = a["time"] > start
        assert resumed.sum() >= 5 and np.array_equal(a["time"], b["time"])
        for column in ("iterations", "bonds"):
            np.testing.assert_array_equal(a[column][resumed], b[column][resumed], err_msg=f"{ranks} {column}")
        for column in ("theta_mean", "theta_max", "volume_fraction", "current_mean"):
            np.testing.assert_allclose(b[column][resumed], a[column][resumed], rtol=decomposition_rtol, atol=0.0,
                                       err_msg=f"{ranks} ranks {column}")
        for phase in ("compact", "hold"):
            snap_one, snap = (read_dump(d / f"snapshot.end_{phase}.lammpstrj") for d in (one, folder))
            np.testing.assert_array_equal(snap_one["id"], snap["id"])
            for column in ("x", "y", "z"):
                np.testing.assert_allclose(snap[column], snap_one[column], rtol=0, atol=1e-9, err_msg=f"{ranks} {phase}")  # m
            for column in ("d_temperature", "d_current", "d_joule", "d_stiffness"):
                np.testing.assert_allclose(snap[column], snap_one[column], rtol=decomposition_rtol, atol=0.0,
                                           err_msg=f"{ranks} ranks, end of {phase}: {column}")
    compact_end = read_dump(one / "snapshot.end_compact.lammpstrj")
    assert compact_end["d_current"].min() > 0 and np.ptp(compact_end["d_temperature"]) > 0   # fields were compared
    assert a["current_mean"][a["time"] > phases["hold"]].min() == 0.0   # the circuit opened inside the segment


def read_dump(path: Path) -> dict[str, np.ndarray]:
    """The last frame of a LAMMPS text dump, columns by name."""
    lines = path.read_text().splitlines()
    start = max(k for k, line in enumerate(lines) if line.startswith("ITEM: ATOMS"))
    names = lines[start].split()[2:]
    table_ = np.loadtxt(lines[start + 1:], ndmin=2)
    return {name: table_[:, c] for c, name in enumerate(names)}


def test_every_shipped_scene_numbers_its_atoms_by_position():
    """create_atoms (random or on a lattice) numbers atoms rank by rank; each shipped script that
    creates atoms follows that with ``reset_atoms id sort yes`` before anything refers to an id,
    so ids, dumps and per-atom comparisons are independent of the rank count (the two-rank test
    above checks the effect on in.zohdi2014)."""
    inputs = SCENE.parent
    creating = [path for path in sorted(inputs.iterdir())
                if any(line.split()[:1] == ["create_atoms"] for line in path.read_text().splitlines())]
    assert {p.name for p in creating} >= {"in.zohdi2014", "scene_bed.in", "in.bench_softbond"}
    for path in creating:
        words = [line.split("#")[0].split() for line in path.read_text().splitlines()]
        words = [w for w in words if w]
        last_create = max(k for k, w in enumerate(words) if w[0] == "create_atoms")
        assert words[last_create + 1][:4] == ["reset_atoms", "id", "sort", "yes"], path.name
