"""Memory cuts of issue 16 (docs/profile_memory.md), each checked against the form it replaced,
per atom id, on a real small LAMMPS system.

The system: a jittered, compacted fcc bed of the paper's spheres between two walls, periodic in
y and z with an atom map (as the shipped scenes: a partner across a periodic boundary is then
recorded as its owned atom).

- The plugin writes the touching pairs straight into the graph's arrays (no copy kept in C++):
  the pairs, by atom ids, are LAMMPS's own ``compute pair/local`` ones; distances agree to
  1e-15 relative (both are sqrt of the same sum of squares) and the contact radius and area are
  fixes/geometry.py's bitwise (the same operations); an array too small for the contacts (the
  margin overrun when contacts form) is refilled, with the same answer.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

mpi = pytest.importorskip("mpi4py.MPI")  # before lammps (docs/design.md sec. 3)

from coupler.engine import Engine  # noqa: E402
from coupler.graph import build_graph  # noqa: E402
from fixes.geometry import pair_contact_area  # noqa: E402

R = 0.075
A = 0.97 * 2 * R * math.sqrt(2.0)   # fcc cell edge: nearest neighbours at 0.97 D
CELLS = (4, 3, 3)                   # 144 spheres
MODEL = "hertz/material 1e7 0.3 0.3 tangential linear_nohistory 1.0 0.1"


@pytest.fixture(scope="module")
def bed():
    nx, ny, nz = CELLS
    floor, top = 0.25 * A - 0.97 * R, 0.25 * A + (2 * nx - 1) * 0.5 * A + 0.97 * R
    eng = Engine()
    lines = [
        "units si", "atom_style sphere", "atom_modify map array", "boundary f p p", "comm_modify vel yes",
        f"region box block {floor - 0.05} {top + 0.05} 0 {ny * A} 0 {nz * A} units box",
        "create_box 1 box", f"lattice fcc {A} origin 0.25 0.25 0.25",
        f"region bed block 0 {nx * A} 0 {ny * A} 0 {nz * A} units box", "create_atoms 1 region bed",
        "set type 1 diameter 0.15", "set type 1 density 2000",
        "displace_atoms all random 0.00075 0.00075 0.00075 11 units box",
        "neighbor 0.015 bin", "pair_style granular", f"pair_coeff * * {MODEL}",
        f"fix cold all wall/gran granular {MODEL} xplane {floor} {top} contacts",
    ]
    for line in lines:
        eng.command(line)
    eng.define_contact_computes()   # LAMMPS's own pairs, the reference
    eng.command("run 0")
    yield eng
    eng.close()


def _by_ids(tag, i, j, *values):
    """Contacts as rows (smaller id, larger id, values...) sorted by the ids."""
    lo, hi = np.minimum(tag[i], tag[j]), np.maximum(tag[i], tag[j])
    order = np.lexsort((hi, lo))
    return np.column_stack([lo[order], hi[order]] + [np.asarray(v)[order] for v in values])


def test_plugin_contacts_are_lammps_pairs(bed):
    eng = bed
    g = build_graph(eng).local
    assert g.n > g.nlocal and g.ncontacts > 2 * g.nlocal   # ghost slots (periodic images), a bed
    reference = eng.contacts()   # LAMMPS's compute property/local + pair/local, by atom ids
    ours = _by_ids(g.tag, g.i, g.j, g.distance)
    theirs = _by_ids(np.concatenate([reference.tag_i, reference.tag_j]), np.arange(len(reference)),
                     len(reference) + np.arange(len(reference)), reference.distance)
    assert ours.shape == theirs.shape
    np.testing.assert_array_equal(ours[:, :2], theirs[:, :2])
    np.testing.assert_allclose(ours[:, 2], theirs[:, 2], rtol=1e-15, atol=0.0)
    a, area = pair_contact_area(g.radius[g.i], g.radius[g.j], g.distance)
    found = g.exchange.contacts()
    np.testing.assert_array_equal(found[3], a)
    np.testing.assert_array_equal(found[4], area)


def test_contacts_refilled_when_the_arrays_are_too_small(bed):
    eng = bed
    exchange = build_graph(eng).local.exchange
    before = exchange.contacts()
    exchange._contact_capacity = 5   # as if many contacts had formed since the last find
    after = exchange.contacts()
    for old, new in zip(before, after):
        np.testing.assert_array_equal(old, new)
    assert exchange._contact_capacity >= len(after[0])


def test_cluster_memo_and_graphs_share_the_contact_list(bed):
    """Graphs of one topology share one (read-only) contact list; fixes.distributed.cluster_max's
    memo keeps no copy of it (the topology's number, the mask and the values): a repeated call
    reuses the answer (one reduction, no search), a changed mask is searched again; every answer
    equals the memo-free one per atom id."""
    from fixes.distributed import cluster_max

    g = build_graph(bed).local
    again = build_graph(bed).local
    assert again.i is g.i and again.j is g.j and not g.i.flags.writeable
    values = np.zeros((g.nlocal, 1))
    values[0, 0] = 1.0
    connected = np.ones(g.ncontacts, dtype=bool)
    memo = {}
    first = cluster_max(again, connected, values, memo)
    np.testing.assert_array_equal(first, cluster_max(again, connected, values))
    kept = sum(a.nbytes for a in memo["key"])
    assert kept <= connected.nbytes + values.nbytes + 64   # no per-contact index copy
    reductions = again.exchange.reductions
    np.testing.assert_array_equal(cluster_max(again, connected, values, memo), first)
    assert again.exchange.reductions == reductions + 1   # the memo's one agreement, no search passes
    lonely = int(np.max(again.i))   # an atom cut off from the bed: its own cluster, without the value
    connected[(again.i == lonely) | (again.j == lonely)] = False
    cut = cluster_max(again, connected, values, memo)
    np.testing.assert_array_equal(cut, cluster_max(again, connected, values))
    assert lonely != 0 and cut[lonely, 0] == 0.0 and np.count_nonzero(cut[:, 0]) == again.nlocal - 1


def test_contacts_refilled_on_one_rank_only_keep_the_collectives():
    """tests/memory_ranks_check.py on 2 ranks: rank 0 alone walks the neighbour list twice; the
    graphs agree by atom ids and the compiled current solve on them agrees bitwise per atom id
    (a rank that skipped or repeated the halo's collectives would hang or fail here)."""
    import json
    import os
    import pathlib
    import subprocess
    import sys

    here = pathlib.Path(__file__).parent
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=os.pathsep.join(
        [str(here)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    mpirun = pathlib.Path(sys.executable).with_name("mpirun")
    done = subprocess.run([str(mpirun), "-np", "2", sys.executable, str(here / "memory_ranks_check.py")],
                          env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads([x for x in done.stdout.splitlines() if x.startswith("RESULT ")][-1][len("RESULT "):])
    assert result["same_pairs"]
    plain = np.array(result["plain"])
    assert plain.shape == (1000,) and np.count_nonzero(plain) > 100   # a current flows
    np.testing.assert_array_equal(np.array(result["refilled"]), plain)


def test_a_plain_run_loads_no_library_it_does_not_use(tmp_path):
    """`sinter run` of a script without sinter fixes (the memory bench's child, a 500-sphere bed
    with effects none) imports neither OpenSSL's hashlib (3.5 MiB: only restarts and the
    plugin's source hash take a hash) nor scipy, matplotlib or MDAnalysis."""
    import json
    import subprocess
    import sys

    from conftest import subprocess_env
    from coupler.bench.coupling import write_bed_script

    script = write_bed_script(tmp_path / "in.bed", 500, "none", 5)
    code = "import sys\nfrom coupler.bench.memory import child_main\nchild_main(sys.argv[1], sys.argv[2])\n"
    done = subprocess.run([sys.executable, "-c", code, str(script), str(tmp_path / "run")], env=subprocess_env(),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(next(line for line in done.stdout.splitlines() if line.startswith("RESULT "))[7:])
    assert result["status"] == 0 and "lammps" in result["modules"] and "numpy" in result["modules"]
    loaded = set(result["modules"]) & {"hashlib", "_hashlib", "scipy", "matplotlib", "MDAnalysis"}
    assert not loaded, loaded
