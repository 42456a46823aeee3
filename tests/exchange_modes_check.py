"""The heat kernels and the compiled CG with the graph's exchange mode against LAMMPS's own
all-ghost communication (run under ``mpirun -np 1`` or ``-np 2``).

The bed: the paper's fcc spheres (R = 0.075 m, 3% overlap, jittered by up to 1% of R), periodic
in y (one rank sees periodic images; two ranks, ``processors 1 2 1``, share two boundaries
along y), an atom map, two walls along x (one conducting, one held). On one rank the graph's
mode is "none" (the atom map puts every partner on an own atom: no exchange), on two "direct"
(fix SINTER/COMM's halo of the contacts). The same graph with the mode forced to "lammps" is
the old path. Compared per atom id with no tolerance: the heat step (theta, rate, wall power),
the heat rate, a re-solve with another Joule heat on the kept operator, eq 42's adjacency and
degree sums and the current's solve (mdic). With one
remote image per atom (the map) and at most one other rank, every own row receives at most one
nonzero ghost sum in either path, so the sums are bitwise the same; with more peers the order
of the folded terms may differ (1e-15 relative). Rank 0 prints one JSON line: the modes and, per
path, the ghost exchanges and the compiled CG's reductions of the heat step.
"""
from __future__ import annotations

import dataclasses
import json
import weakref
import math

import mpi4py.MPI as MPI  # before lammps (docs/design.md sec. 3)
import numpy as np

from coupler.engine import Engine
from coupler.graph import build_graph
from fixes import thermal
from fixes.local_solves import heat_rate_at, trapezoidal_step_local, zohdi_current_local

R = 0.075
A = 0.97 * 2 * R * math.sqrt(2.0)
CELLS = (6, 4, 3)
MODEL = "hertz/material 1e7 0.3 0.3 tangential linear_nohistory 1.0 0.1"


def bed() -> Engine:
    nx, ny, nz = CELLS
    floor, top = 0.25 * A - 0.97 * R, 0.25 * A + (2 * nx - 1) * 0.5 * A + 0.97 * R
    eng = Engine()
    for line in [
        "units si", "atom_style sphere", "atom_modify map array", "boundary f p f", "comm_modify vel yes",
        "processors 1 * 1",
        f"region box block {floor - 0.05} {top + 0.05} 0 {ny * A} -0.1 {nz * A + 0.1} units box",
        "create_box 1 box", f"lattice fcc {A} origin 0.25 0.25 0.25",
        f"region bed block 0 {nx * A} 0 {ny * A} 0 {nz * A} units box", "create_atoms 1 region bed",
        "set type 1 diameter 0.15", "set type 1 density 2000",
        "displace_atoms all random 0.00075 0.00075 0.00075 11 units box",
        "neighbor 0.015 bin", "pair_style granular", f"pair_coeff * * {MODEL}",
        f"fix cold all wall/gran granular {MODEL} xplane {floor} NULL contacts",
        f"fix hot all wall/gran granular {MODEL} xplane NULL {top} contacts",
        "run 0",
    ]:
        eng.command(line)
    return eng


def by_tag(g, values) -> np.ndarray:
    """Own atoms' values of every rank by atom id (rank 0's answer; None elsewhere)."""
    pairs = MPI.COMM_WORLD.gather((g.tag[: g.nlocal].copy(), np.asarray(values)[: g.nlocal].copy()), root=0)
    if pairs is None:
        return None
    tags = np.concatenate([t for t, _ in pairs])
    out = np.zeros(int(tags.max()) + 1)
    out[tags] = np.concatenate([v for _, v in pairs])
    return out


def run(g) -> tuple[dict, dict]:
    """The kernels' answers on graph g and the heat step's communication."""
    by_id = np.random.default_rng(7).uniform(size=(4, int(MPI.COMM_WORLD.allreduce(int(g.tag.max()), MPI.MAX)) + 1))
    own = g.tag[: g.nlocal]
    theta, rate_now, joule, x_own = (300.0 + 400.0 * by_id[0][own], 50.0 * (by_id[1][own] - 0.5),
                                     20.0 * by_id[2][own], by_id[3][own])
    a, area = g.pair_geometry()
    k = 20.0 + 30.0 * by_id[3][g.tag]   # W/(m K) per slot, by atom id
    G = thermal.pair_conductance("zohdi", k[g.i], k[g.j], a, g.distance)
    wall = g.walls["cold"].index
    net = thermal.ThermalNetwork(g.i, g.j, G, wall, np.full(len(wall), 2.0), 290.0)
    held = g.walls["hot"].index
    capacity = np.full(g.nlocal, 4.0e3)
    before = g.exchange.counts(), g.exchange.reductions
    step = trapezoidal_step_local(g, theta, capacity, 0.01, net, joule, rate_now, held=held, held_temperature=900.0)
    after = g.exchange.counts(), g.exchange.reductions
    memo = {}   # a re-solve with another Joule heat: the kept operator, theta* spread by the mode
    trapezoidal_step_local(g, theta, capacity, 0.01, net, joule, rate_now, held=held, held_temperature=900.0,
                           memo=memo)
    kept = trapezoidal_step_local(g, theta, capacity, 0.01, net, 2.0 * joule, rate_now, held=held,
                                  held_temperature=900.0, memo=memo)
    rate, walls = heat_rate_at(g, net, theta, joule)
    adjacency, degree = g.exchange.adjacency_degree(g.i, g.j, area, x_own, g.n, mode=g.exchange.exchange_mode(g))
    electrodes = [(g.walls["cold"].index, 2e3), (held, 0.0)]
    current = zohdi_current_local(g, area, electrodes, closed=True, rtol=1e-10, preconditioner="mdic")
    values = {"theta": step.theta, "rate": step.rate, "walls": step.wall_power, "heat_rate": rate,
              "heat_walls": walls, "kept_theta": kept.theta, "kept_rate": kept.rate, "adjacency": adjacency, "degree": degree, "J": current.J}
    counts = {"exchanges": after[0][2] - before[0][2], "reductions": after[1] - before[1],
              "values_packed": after[0][0] + after[0][1] - before[0][0] - before[0][1],
              "heat_iterations": step.iterations, "current_iterations": current.iterations}
    return {k: by_tag(g, v) for k, v in values.items()}, counts


def main() -> None:
    eng = bed()
    g = build_graph(eng, ["cold", "hot"]).local
    modes = {v: k for k, v in g.exchange.EXCHANGE_MODES.items()}
    mode = modes[g.exchange.exchange_mode(g)]
    reaching = int(MPI.COMM_WORLD.allreduce(int(np.count_nonzero(g.j >= g.nlocal)), MPI.SUM))
    new, new_counts = run(g)
    old_graph = dataclasses.replace(g, halo_generation=None)   # not the halo's: LAMMPS's comm
    if MPI.COMM_WORLD.size == 1:   # "none" comes first there: forced off for the old path
        g.exchange._reach_memo = (weakref.ref(old_graph.j), (g.nlocal, g.n, len(g.i)), True)
    assert g.exchange.exchange_mode(old_graph) == g.exchange.EXCHANGE_MODES["lammps"]
    old, old_counts = run(old_graph)
    if MPI.COMM_WORLD.rank == 0:
        differ = {k: float(np.max(np.abs(new[k] - old[k]))) for k in new}
        print("RESULT " + json.dumps({"mode": mode, "ranks": MPI.COMM_WORLD.size, "atoms": eng.natoms,
                                      "contacts_to_ghost_slots": reaching, "max_difference": differ,
                                      "new": new_counts, "old": old_counts,
                                      "theta_range": [float(np.ptp(new["theta"][new["theta"] > 0]))]}))
    eng.close()


if __name__ == "__main__":
    main()
