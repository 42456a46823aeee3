"""The contact arrays refilled on one rank only (run under ``mpirun -np N``): tests/test_memory.py.

The frozen bed of tests/precond_ranks_check.py. A graph is built as usual, then again with rank
0's contact arrays made too small (as if contacts had formed there since the last find: the
plugin counts, the arrays grow, it walks the neighbour list again, on that rank only) while the
other ranks fill theirs at once; the direct halo of the compiled CG is built once per call on
every rank all the same. The current (eq 42, model zohdi, the default mdic preconditioner) is
then solved on both graphs. Rank 0 prints one JSON line: by atom id, both currents, and whether
the two graphs hold the same pairs by atom ids on every rank.
"""
from __future__ import annotations

import json

import mpi4py.MPI as MPI  # before lammps (docs/design.md sec. 3)
import numpy as np

from coupler.graph import build_graph
from fixes.local_solves import zohdi_current_local
from precond_ranks_check import bed


def pairs(g):
    lo, hi = np.minimum(g.tag[g.i], g.tag[g.j]), np.maximum(g.tag[g.i], g.tag[g.j])
    return sorted(zip(lo.tolist(), hi.tolist()))


def current(g):
    _, area = g.pair_geometry()
    electrodes = [(g.walls["bottom"].index, 2e3), (g.walls["top"].index, 0.0)]
    return zohdi_current_local(g, area, electrodes, closed=False, preconditioner="mdic").J


if __name__ == "__main__":
    comm = MPI.COMM_WORLD
    eng = bed()
    plain = build_graph(eng, ["bottom", "top"]).local
    first = current(plain)
    if comm.rank == 0:
        plain.exchange._contact_capacity = 5
    refilled = build_graph(eng, ["bottom", "top"]).local
    second = current(refilled)
    same = comm.allreduce(int(pairs(plain) == pairs(refilled)), op=MPI.MIN)
    tags = comm.gather(plain.tag[: plain.nlocal].tolist(), root=0)
    parts = comm.gather((first.tolist(), second.tolist()), root=0)
    eng.close()
    if comm.rank == 0:
        order = np.argsort(np.concatenate(tags))
        out = {name: np.concatenate([p[k] for p in parts])[order].tolist() for k, name in enumerate(("plain", "refilled"))}
        out["same_pairs"] = bool(same)
        print("RESULT " + json.dumps(out), flush=True)
