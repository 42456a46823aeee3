"""The distributed field solves (issue 16): the same answer on 1, 2 and 4 ranks per atom id, the
same answer as the serial direct solver, and a per-iteration communication independent of the
global atom count. Through mpirun of the venv's mpich (4 ranks on this 2-core machine run
oversubscribed, which mpich's launcher allows without a flag: correctness only)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

TESTS = Path(__file__).parent
SCENE = TESTS / "scenes" / "in.frozen_bed"
MPIRUN = Path(sys.executable).with_name("mpirun")
# The CG stops at a relative residual of 1e-12 (fixes.distributed.pcg); the decomposition changes
# the summation order of every product and reduction, so two runs differ by the solver's
# tolerance times the conditioning of this small bed (~1e2), far below the 1e-10.
RANKS_RTOL = 1e-10
COLUMNS = ("id", "current", "temperature", "joule")


def sinter_run(out: Path, model: str, solver: str = "cg", ranks: int = 1) -> np.ndarray:
    command = [sys.executable, "-m", "coupler", "run", str(SCENE), "--out", str(out), "--quiet",
               "-var", "model", model, "-var", "solver", solver]
    if ranks > 1:
        command = [str(MPIRUN), "-np", str(ranks)] + command
    done = subprocess.run(command, env=dict(os.environ, OMP_NUM_THREADS="1"), capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return np.loadtxt(out / "final.dump", skiprows=9)


def relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per column: max |a - b| / max |a|."""
    return np.abs(a - b).max(axis=0) / np.maximum(np.abs(a).max(axis=0), 1e-300)


@pytest.mark.parametrize("model", ["zohdi", "kirchhoff"])
def test_frozen_bed_same_on_1_2_4_ranks_and_as_the_direct_solver(tmp_path, model):
    one = sinter_run(tmp_path / "cg1", model)
    assert one.shape == (1000, len(COLUMNS))
    assert np.array_equal(one[:, 0], np.arange(1, 1001))   # sorted by id: rows compare per atom
    current, theta = one[:, COLUMNS.index("current")], one[:, COLUMNS.index("temperature")]
    assert np.ptp(current) > 0.1 * np.abs(current).max()    # a real field, not a constant
    assert theta.max() == 1000.0 and np.ptp(theta[theta < 1000.0]) > 0.0
    direct = sinter_run(tmp_path / "direct1", model, solver="direct")
    assert relative(direct, one).max() <= RANKS_RTOL, relative(direct, one)
    for ranks in (2, 4):
        many = sinter_run(tmp_path / f"cg{ranks}", model, ranks=ranks)
        assert relative(one, many).max() <= RANKS_RTOL, (ranks, relative(one, many))


def test_communication_per_iteration_does_not_grow_with_the_atom_count():
    done = subprocess.run([str(MPIRUN), "-np", "2", sys.executable, str(TESTS / "field_comm_check.py")],
                          env=dict(os.environ, OMP_NUM_THREADS="1"), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    line = [x for x in done.stdout.splitlines() if x.startswith("RESULT ")][-1]
    per_rank = json.loads(line[len("RESULT "):])
    for small, large in per_rank:
        assert (small["atoms"], large["atoms"]) == (4000, 20000)
        assert large["nlocal"] >= 4 * small["nlocal"]
        # the ghost layer of the rank boundary: the same cross-section, the same halo
        assert small["halo_values_per_product"] == large["halo_values_per_product"] > 0
        assert small["halo_values_per_product"] <= 2 * small["nghost"] < small["nlocal"]
        # the compiled Jacobi-CG: p.Ap, then r.z and r.r: two reductions of three doubles per iteration
        for case in (small, large):
            assert case["reductions_per_iteration"] == 2.0
            assert case["reduced_values_per_iteration"] == 3.0


def test_communication_of_a_whole_stagger_iteration_does_not_grow_with_the_atom_count():
    """Everything a coupled window sends per stagger iteration (restore, mechanics re-run, the
    contact graph, current and heat solves, softening, the eq-47 measures, the accepted window's
    outputs), counted on 2 ranks for the 4e3 and 2e4 slabs of one cross-section: the Python-level
    collectives, the compiled CG's reductions and the plugin's ghost values per exchange are the
    same for both (tests/field_comm_check.py, stagger_iteration)."""
    done = subprocess.run([str(MPIRUN), "-np", "2", sys.executable, str(TESTS / "field_comm_check.py"), "stagger"],
                          env=dict(os.environ, OMP_NUM_THREADS="1"), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    line = [x for x in done.stdout.splitlines() if x.startswith("RESULT ")][-1]
    for small, large in json.loads(line[len("RESULT "):]):
        assert (small["atoms"], large["atoms"]) == (4000, 20000)
        assert small["status"] == large["status"] == 0
        # softening feeds the mechanics: every window iterates (K = 2), the same on both slabs
        assert small["iterations"] == large["iterations"] == 2 * small["windows"] > 0
        # a gathered per-atom array would add >= 8 bytes x 16000 atoms = 128 kB per iteration;
        # what remains are scalars (pickled integers of the larger slab may be a byte longer)
        assert small["collective_bytes_per_iteration"] > 0
        assert abs(large["collective_bytes_per_iteration"] - small["collective_bytes_per_iteration"]) \
            <= 0.05 * small["collective_bytes_per_iteration"]
        assert large["collective_calls_per_iteration"] == small["collective_calls_per_iteration"]
        assert large["cg_reduced_bytes_per_iteration"] == small["cg_reduced_bytes_per_iteration"] > 0
        assert large["halo_values_per_exchange"] == small["halo_values_per_exchange"] > 0
        assert large["exchanges_per_iteration"] == small["exchanges_per_iteration"] > 0


@pytest.mark.parametrize("ranks", [1, 2])
def test_heat_kernels_exchange_mode_same_bits_as_lammps_comm(ranks):
    """The heat kernels (trapezoid prepare/finish, heat rate, eq 42's adjacency and degree) and
    the compiled CGs with the graph's exchange mode ("none" on one rank with an atom map,
    fix SINTER/COMM's direct halo on two) against the same graph forced to LAMMPS's all-ghost
    comm: per atom id with no tolerance (tests/exchange_modes_check.py says why the sums are
    bitwise); one rank makes no exchange, two ranks the same number with fewer values packed."""
    command = [sys.executable, str(TESTS / "exchange_modes_check.py")]
    if ranks > 1:
        command = [str(MPIRUN), "-np", str(ranks)] + command
    done = subprocess.run(command, env=dict(os.environ, OMP_NUM_THREADS="1"), capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    line = [x for x in done.stdout.splitlines() if x.startswith("RESULT ")][-1]
    result = json.loads(line[len("RESULT "):])
    assert result["mode"] == ("none" if ranks == 1 else "direct")
    assert result["theta_range"][0] > 100.0               # the step moved heat: the comparison matters
    assert all(v == 0.0 for v in result["max_difference"].values()), result["max_difference"]
    new, old = result["new"], result["old"]
    assert new["heat_iterations"] == old["heat_iterations"] > 0 and new["reductions"] == old["reductions"]
    if ranks == 1:
        assert result["contacts_to_ghost_slots"] == 0 and new["exchanges"] == 0 < old["exchanges"]
    else:
        assert result["contacts_to_ghost_slots"] > 0
        assert new["exchanges"] == old["exchanges"] and new["values_packed"] < old["values_packed"]
