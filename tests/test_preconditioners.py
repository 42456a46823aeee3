"""The compiled CG's preconditioners (fixes/plugin/sinter_precond.h) on a real LAMMPS bed: each
gives the direct solution of eq 42 to the solver's tolerance, keeps CG a descent method in the
energy norm (what a symmetric positive definite preconditioner guarantees), and the incomplete
factors need fewer iterations than Jacobi; and each gives the same current per atom id on 1, 2
and 4 ranks (tests/precond_ranks_check.py through mpirun; 4 oversubscribed, correctness only)."""
from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from coupler.bench.coupling import write_bed_script
from coupler.engine import Engine
from coupler.graph import build_graph
from fixes.distributed import MIC_RELAXATION, PRECONDITIONERS, RowLaplacian, row_sum
from fixes.electric import _pinned_values
from fixes.local_solves import zohdi_current_local

J_STAR = 1e5
# The CG stops at ||b - A x|| <= 1e-12 ||b||; the error is at most cond(A) (~30 for this
# 1e3-sphere bed after diagonal scaling, ~1e3 unscaled) times that, so 1e-8 of J* is far above
# the solver's error and far below any wrong answer.
SOLVE_RTOL = 1e-12
DIRECT_ATOL = 1e-8 * J_STAR


@pytest.fixture(scope="module")
def bed(tmp_path_factory):
    """A frozen compacted fcc bed of ~1e3 spheres (coupler/bench/coupling.py) with areas
    perturbed by up to 1%, the electrodes its bottom wall (J*) and its platen (0)."""
    script = write_bed_script(pathlib.Path(tmp_path_factory.mktemp("bed")) / "in.bed", 1000, "none", 0)
    eng = Engine()
    for line in script.read_text().splitlines():
        if line.split()[:1] not in (["run"], ["thermo"]):
            eng.command(line)
    eng.command("run 0")
    g = build_graph(eng, ["bottom", "platen"]).local
    _, area = g.pair_geometry()
    area = area * (1.0 + 0.01 * np.random.default_rng(1).uniform(size=area.size))
    electrodes = [(g.walls["bottom"].index, J_STAR), (g.walls["platen"].index, 0.0)]
    yield eng, g, area, electrodes
    eng.close()


def direct_current(g, area, electrodes) -> np.ndarray:
    """Eq 42 gathered into one sparse matrix and solved by SuperLU (one rank: every partner slot
    is an own atom, or a ghost image of one, found by its tag)."""
    n = g.nlocal
    owner = {int(t): k for k, t in enumerate(g.tag[:n])}
    j = np.array([owner[int(t)] for t in g.tag[g.j]])
    i = g.i
    lap = sp.coo_array((np.concatenate([-area, -area]), (np.concatenate([i, j]), np.concatenate([j, i]))),
                       shape=(n, n)).tocsr()
    lap = lap - sp.diags_array(np.asarray(lap.sum(axis=1)).ravel())
    index = np.concatenate([ix for ix, _ in electrodes])
    value = np.concatenate([np.full(len(ix), J) for ix, J in electrodes])
    pinned, J = _pinned_values(n, index, value)
    free, fixed = np.flatnonzero(~pinned), np.flatnonzero(pinned)
    J[free] = spla.spsolve(lap[free][:, free].tocsc(), -(lap[free][:, fixed] @ J[fixed]))
    return J


def test_every_preconditioner_gives_the_direct_solution(bed):
    _, g, area, electrodes = bed
    reference = direct_current(g, area, electrodes)
    assert np.ptp(reference) > 0.5 * J_STAR   # a real field between the electrodes
    iterations = {}
    for name in PRECONDITIONERS:
        res = zohdi_current_local(g, area, electrodes, closed=True, rtol=SOLVE_RTOL, preconditioner=name)
        assert res.residual <= SOLVE_RTOL
        assert np.abs(res.J - reference).max() <= DIRECT_ATOL, name
        iterations[name] = res.iterations
    # the incomplete factors carry the block's couplings: they must pay in iterations
    for name in ("ic0", "mic0", "dic", "mdic"):
        assert iterations[name] < 0.75 * iterations["jacobi"], iterations


@pytest.mark.parametrize("name", ["ic0", "mdic"])
def test_a_kept_sparsity_pattern_serves_new_values_and_is_rebuilt_for_new_rows(bed, name):
    """The compiled preconditioner keeps its block's pattern between solves (same contacts and
    free rows: only the values are refilled). Solves in sequence -- new areas on the kept
    pattern, then fewer electrodes (other free rows: a new pattern), then the first system
    again -- each give the direct solution of their own system."""
    _, g, area, electrodes = bed
    changed = area * (1.0 + 0.05 * np.random.default_rng(7).uniform(size=area.size))
    one_electrode_less = [electrodes[0], (electrodes[1][0][: len(electrodes[1][0]) // 2], 0.0)]
    for a, e in ((area, electrodes), (changed, electrodes), (changed, one_electrode_less), (area, electrodes)):
        res = zohdi_current_local(g, a, e, closed=True, rtol=SOLVE_RTOL, preconditioner=name)
        assert res.residual <= SOLVE_RTOL
        assert np.abs(res.J - direct_current(g, a, e)).max() <= DIRECT_ATOL, name


@pytest.mark.parametrize("name", PRECONDITIONERS)
def test_cg_descends_monotonically_in_the_energy_norm(bed, name):
    """CG minimises ||x - x*||_A over a growing Krylov space only when the preconditioner is
    SPD: every iterate (the solve stopped after k iterations) is closer in the A-norm."""
    _, g, area, electrodes = bed
    index = np.concatenate([ix for ix, _ in electrodes])
    pinned, J = _pinned_values(g.nlocal, index, np.concatenate([np.full(len(ix), v) for ix, v in electrodes]))
    free = ~pinned
    pinned_slots = g.spread(J)
    b = np.where(free, row_sum(g, area * pinned_slots[g.j], area * pinned_slots[g.i]), 0.0)
    op = RowLaplacian(g, area, free)

    def solve(maxiter, rtol=1e-13):
        x, status, iterations, _ = g.compiled_pcg(op.w, free, op.extra, op.diagonal, b, np.zeros(g.nlocal),
                                                  rtol, maxiter, name, MIC_RELAXATION)
        return x, status, iterations

    exact, status, needed = solve(10_000, rtol=1e-14)
    assert status == 0
    energy = []
    for k in range(1, needed + 1):
        x, status, iterations = solve(k)
        assert iterations == k and status in (0, 1)
        e = x - exact
        energy.append(float(e @ op(e)))
        if energy[-1] <= 1e-20 * float(exact @ op(exact)):   # at round-off: the descent is complete
            break
    assert len(energy) > 5
    assert all(later < earlier for earlier, later in zip(energy, energy[1:])), (name, energy)


MPIRUN = pathlib.Path(sys.executable).with_name("mpirun")
# each rank count solves to ||r|| <= 1e-12 ||b|| with its own blocks (block Jacobi over ranks):
# the answers differ by the solver's tolerance times this bed's conditioning (~1e2)
RANKS_RTOL = 1e-10


def test_every_preconditioner_gives_the_same_current_on_1_2_4_ranks():
    results = []
    for ranks in (1, 2, 4):
        done = subprocess.run([str(MPIRUN), "-np", str(ranks), sys.executable,
                               str(pathlib.Path(__file__).with_name("precond_ranks_check.py"))],
                              env=dict(os.environ, OMP_NUM_THREADS="1"), capture_output=True, text=True,
                              timeout=600)
        assert done.returncode == 0, done.stderr[-3000:]
        line = [x for x in done.stdout.splitlines() if x.startswith("RESULT ")][-1]
        results.append(json.loads(line[len("RESULT "):]))
    for name in PRECONDITIONERS:
        one = np.array(results[0][name]["J"])
        assert one.shape == (1000,) and np.ptp(one) > 0.5 * 2e3   # by atom id, a real field
        for many in results[1:]:
            assert np.abs(np.array(many[name]["J"]) - one).max() <= RANKS_RTOL * np.abs(one).max(), name
