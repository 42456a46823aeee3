"""The plugin's compiled field kernels (fixes/plugin/sinter_kernels.h) against the numpy forms
they replace, per contact and per atom id, on a real small LAMMPS system.

The system: a compacted fcc bed of the paper's spheres (R = 0.075 m, neighbours overlapping by
3% of the diameter, positions jittered by up to 1% of R so that distances and contact areas
differ from contact to contact), periodic in y and z and without an atom map, so that contacts
across periodic images reach ghost slots (the kernels' forward and reverse exchanges matter
on one rank too), between two walls along x: one conducting (a wall contact
list), one held at a fixed temperature (held particles). Temperatures, heat rates and Joule heats
are random per atom.

Tolerances: the kernels do the numpy forms' floating-point operations in the same order, so
per contact the conductances agree to 1e-15 relative (bitwise in practice); the heat step's two
CG solves run the same iteration on the same numbers, so temperatures agree to 1e-12 relative
(the CG's rtol, relative to the heat moved) and the heat rates to 1e-9 of their largest value
(a rate is a difference of conductive flows some 1e3 larger than itself).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

mpi = pytest.importorskip("mpi4py.MPI")  # before lammps (docs/design.md sec. 3)

from coupler.engine import Engine  # noqa: E402
from coupler.graph import build_graph  # noqa: E402
from fixes import thermal  # noqa: E402
from fixes.local_solves import trapezoidal_step_local  # noqa: E402

R = 0.075
A = 0.97 * 2 * R * math.sqrt(2.0)   # fcc cell edge: nearest neighbours at 0.97 D
CELLS = (4, 3, 3)                   # along x (between the walls), y, z: 144 spheres
MODEL = "hertz/material 1e7 0.3 0.3 tangential linear_nohistory 1.0 0.1"


@pytest.fixture(scope="module")
def bed():
    nx, ny, nz = CELLS
    floor, top = 0.25 * A - 0.97 * R, 0.25 * A + (2 * nx - 1) * 0.5 * A + 0.97 * R
    eng = Engine()
    for line in [
        "units si", "atom_style sphere", "boundary f p p", "comm_modify vel yes",
        f"region box block {floor - 0.05} {top + 0.05} 0 {ny * A} 0 {nz * A} units box",
        "create_box 2 box", f"lattice fcc {A} origin 0.25 0.25 0.25",
        f"region bed block 0 {nx * A} 0 {ny * A} 0 {nz * A} units box", "create_atoms 1 region bed",
        "set type 1 diameter 0.15", "set type 1 density 2000", "set type 1 type/fraction 2 0.5 7",
        "set type 2 diameter 0.15", "set type 2 density 2000",
        "displace_atoms all random 0.00075 0.00075 0.00075 11 units box",
        "neighbor 0.015 bin", "pair_style granular", f"pair_coeff * * {MODEL}",
        f"fix cold all wall/gran granular {MODEL} xplane {floor} NULL contacts",
        f"fix hot all wall/gran granular {MODEL} xplane NULL {top} contacts",
        "run 0",
    ]:
        eng.command(line)
    g = build_graph(eng, ["cold", "hot"]).local
    yield eng, g
    eng.close()


def test_bed_has_periodic_images_walls_and_varied_contacts(bed):
    """The cross-checks below would be weak on a bed without these features."""
    _, g = bed
    assert g.n > g.nlocal and np.any(g.j >= g.nlocal)          # contacts through ghost slots
    assert len(g.walls["cold"].index) > 0 and len(g.walls["hot"].index) > 0
    assert np.ptp(g.distance) > 1e-4 * R                        # jittered: distances differ


@pytest.mark.parametrize("law", thermal.CONDUCTANCE_LAWS)
def test_pair_conductance_per_contact(bed, law):
    _, g = bed
    rng = np.random.default_rng(3)
    k = rng.uniform(5.0, 400.0, g.n)
    k[rng.integers(0, g.n, 5)] = 0.0   # a few non-conducting slots: the harmonic mean's zero branch
    a, _ = g.pair_geometry()
    d = g.distance.copy()
    d[0] = 0.0                          # coincident centres: G = 0 for "zohdi"
    compiled = g.exchange.pair_conductance(law, g.i, g.j, k, a, d)
    reference = thermal.pair_conductance(law, k[g.i], k[g.j], a, d)
    assert np.all(reference >= 0.0) and np.count_nonzero(reference) > len(reference) // 2
    np.testing.assert_allclose(compiled, reference, rtol=1e-15, atol=0.0)


def test_unknown_law_is_refused(bed):
    _, g = bed
    a, _ = g.pair_geometry()
    with pytest.raises(ValueError, match="unknown conductance law"):
        g.exchange.pair_conductance("nope", g.i, g.j, np.ones(g.n), a, g.distance)


@pytest.mark.parametrize("phi", [0.5, 1.0])
def test_trapezoidal_step_per_atom_id(bed, phi):
    _, g = bed
    n = g.nlocal
    rng = np.random.default_rng(5)
    a, _ = g.pair_geometry()
    k = np.where(g.type == 1, 100.0, 30.0)
    cold = g.walls["cold"]
    a_w = np.sqrt(np.maximum(2.0 * g.radius[cold.index] * cold.overlap - cold.overlap ** 2, 0.0))
    net = thermal.ThermalNetwork(
        g.i, g.j, thermal.pair_conductance("zohdi", k[g.i], k[g.j], a, g.distance),
        wall_particles=cold.index, wall_conductance=thermal.wall_conductance("zohdi", k[cold.index], 400.0, a_w,
                                                                             g.radius[cold.index]),
        wall_temperature=rng.uniform(250.0, 350.0, len(cold.index)))
    held = g.walls["hot"].index
    theta = rng.uniform(300.0, 900.0, n)
    capacity = g.mass[:n] * 100.0
    # a short step, so that conduction moves a fair share of the heat in it
    dt = 0.5 * float(np.min(capacity)) / float(np.max(net.conductance))
    rate, joule = rng.normal(0.0, 50.0, n), rng.uniform(0.0, 200.0, n)
    args = (g, theta, capacity, dt, net, joule, rate)
    kw = dict(phi=phi, held=held, held_temperature=1000.0, rtol=1e-13)
    fast = trapezoidal_step_local(*args, **kw)
    slow = trapezoidal_step_local(*args, compiled=False, **kw)
    assert fast.iterations > 1 and fast.iterations == slow.iterations
    by_tag = np.argsort(g.tag[:n])   # per atom id
    moved = np.abs(slow.theta - theta)[by_tag]
    assert np.max(moved) > 1.0      # the step did change temperatures
    np.testing.assert_allclose(fast.theta[by_tag], slow.theta[by_tag], rtol=1e-12, atol=0.0)
    assert np.all(fast.theta[held] == 1000.0)
    scale = np.max(np.abs(slow.rate))
    np.testing.assert_allclose(fast.rate[by_tag], slow.rate[by_tag], rtol=0.0, atol=1e-9 * scale)
    np.testing.assert_allclose(fast.wall_power[by_tag], slow.wall_power[by_tag], rtol=1e-12, atol=1e-12 * scale)
    assert abs(fast.residual) <= 1e-13 and abs(slow.residual) <= 1e-13


def test_adjacency_and_degree_in_one_pass_per_atom_id(bed):
    """Eq 42's right-hand side and the Laplacian's diagonal from one compiled pass (own values
    spread to ghost slots inside): the two numpy sums, per atom id, the same bits."""
    from fixes.distributed import row_sum

    _, g = bed
    rng = np.random.default_rng(13)
    _, area = g.pair_geometry()
    x_own = rng.uniform(-2e3, 2e3, g.nlocal)
    adjacency, degree = g.exchange.adjacency_degree(g.i, g.j, area, x_own, g.n)
    x = g.spread(x_own)
    by_tag = np.argsort(g.tag[: g.nlocal])
    np.testing.assert_array_equal(adjacency[by_tag], row_sum(g, area * x[g.j], area * x[g.i])[by_tag])
    np.testing.assert_array_equal(degree[by_tag], row_sum(g, area)[by_tag])


def _pairs_by_tag(g):
    """The graph's pairs as sorted (smaller tag, larger tag) rows with their distances."""
    ti, tj = g.tag[g.i], g.tag[g.j]
    pairs = np.stack([np.minimum(ti, tj), np.maximum(ti, tj)], axis=1)
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    return pairs[order], g.distance[order]


def test_contact_topology_is_numbered_and_its_pairs_shared_until_it_changes():
    """FieldComm.contacts keeps the index arrays of an unchanged topology (read-only, one number)
    and gives new ones, with a new number, when a pair breaks; the pairs are those a numpy search
    over the positions finds (by atom ids), and their distances follow the moved atom."""
    from coupler.graph import build_graph

    eng = Engine()
    try:
        for line in ["units si", "atom_style sphere", "atom_modify map array", "boundary p p p", "comm_modify vel yes",
                     "region box block 0 0.6 0 0.6 0 0.6 units box", "create_box 1 box",
                     f"lattice fcc {A} origin 0.25 0.25 0.25", "create_atoms 1 box",
                     "set type 1 diameter 0.15", "set type 1 density 2000", "neighbor 0.03 bin",
                     "pair_style granular", f"pair_coeff * * {MODEL}", "run 0"]:
            eng.command(line)
        first = build_graph(eng).local
        again = build_graph(eng).local
        ex = first.exchange
        assert first.ncontacts > 0 and again.i is first.i and again.j is first.j
        assert not first.i.flags.writeable and ex.topology_of(again.i) == ex.topology_of(first.i) is not None
        # a numpy search over all image pairs of the periodic box: the same pairs (by id)
        x, r = np.array(eng.atoms("x")), np.array(eng.atoms("radius"))
        tags, box = np.array(eng.atoms("id")), 0.6
        delta = x[:, None, :] - x[None, :, :]
        delta -= box * np.round(delta / box)
        dist = np.linalg.norm(delta, axis=2)
        a_idx, b_idx = np.nonzero(np.triu(dist < r[:, None] + r[None, :], k=1))
        expected = np.stack([np.minimum(tags[a_idx], tags[b_idx]), np.maximum(tags[a_idx], tags[b_idx])], axis=1)
        expected = expected[np.lexsort((expected[:, 1], expected[:, 0]))]
        pairs, distances = _pairs_by_tag(first)
        np.testing.assert_array_equal(pairs, expected)
        # move one atom a little (no pair breaks): same topology, its distances changed
        eng.command("displace_atoms all random 0.0002 0.0002 0.0002 5 units box")
        eng.command("run 0")
        moved = build_graph(eng).local
        if ex.topology_of(moved.i) is not None:   # LAMMPS kept the atom order: the same arrays
            assert moved.i is first.i
        assert not np.array_equal(_pairs_by_tag(moved)[1], distances)
        # pull one atom out of contact: a new topology, new arrays
        eng.command("group lone id 1")
        eng.command("displace_atoms lone move 0.0 0.0 0.03 units box")
        eng.command("run 0")
        broken = build_graph(eng).local
        assert broken.i is not first.i and ex.topology_of(broken.i) != ex.topology_of(first.i)
        assert ex.topology_of(first.i) is None and len(_pairs_by_tag(broken)[0]) < len(pairs)
    finally:
        eng.close()


def test_cluster_memo_by_topology_answers_as_a_fresh_search():
    """cluster_max's memo keyed by the topology number: reused while topology, connected contacts
    and values stay, searched again when the values or the topology change; every answer is the
    one a search without memo gives, per atom id."""
    from coupler.graph import build_graph
    from fixes.distributed import cluster_max

    eng = Engine()
    try:
        for line in ["units si", "atom_style sphere", "atom_modify map array", "boundary f p p", "comm_modify vel yes",
                     "region box block -0.3 1.0 0 0.6 0 0.6 units box", "create_box 1 box",
                     f"lattice fcc {A} origin 0.25 0.25 0.25",
                     "region bed block 0 0.62 0 0.6 0 0.6 units box", "create_atoms 1 region bed",
                     "region far block 0.70 1.0 0 0.6 0 0.6 units box", "create_atoms 1 region far",
                     "set type 1 diameter 0.15", "set type 1 density 2000", "neighbor 0.03 bin",
                     "pair_style granular", f"pair_coeff * * {MODEL}", "run 0"]:
            eng.command(line)
        g = build_graph(eng).local
        _, area = g.pair_geometry()
        values = np.zeros((g.nlocal, 2))
        values[np.argmin(g.x[: g.nlocal, 0]), 0] = 1.0
        values[np.argmax(g.x[: g.nlocal, 0]), 1] = 1.0
        memo = {}
        fresh = cluster_max(g, area > 0.0, values, None)
        assert 0 < np.count_nonzero(fresh[:, 0]) < g.nlocal        # two clusters: the search matters
        np.testing.assert_array_equal(cluster_max(g, area > 0.0, values, memo), fresh)
        passes = g.exchange.reductions
        np.testing.assert_array_equal(cluster_max(g, area > 0.0, values, memo), fresh)
        assert g.exchange.reductions == passes + 1                # reused: only the agreement
        other = values[:, ::-1].copy()
        np.testing.assert_array_equal(cluster_max(g, area > 0.0, other, memo), cluster_max(g, area > 0.0, other))
        # join the far block to the bed: a new topology, one cluster
        eng.command("region gap block 0.62 0.70 0 0.6 0 0.6 units box")
        eng.command("create_atoms 1 region gap")
        eng.command("set type 1 diameter 0.15")
        eng.command("set type 1 density 2000")
        eng.command("run 0")
        joined = build_graph(eng).local
        _, area2 = joined.pair_geometry()
        v2 = np.zeros((joined.nlocal, 2))
        v2[np.argmin(joined.x[: joined.nlocal, 0]), 0] = 1.0
        v2[np.argmax(joined.x[: joined.nlocal, 0]), 1] = 1.0
        got = cluster_max(joined, area2 > 0.0, v2, memo)
        np.testing.assert_array_equal(got, cluster_max(joined, area2 > 0.0, v2))
    finally:
        eng.close()


def test_heat_resolve_with_another_joule_heat_reuses_the_operator_bitwise(bed):
    """The memo of trapezoidal_step_local: a second step from the same state and network with
    another Joule heat (sinter/thermal's re-solve at the accepted state) equals a fresh step per
    atom id bitwise; with the same Joule heat it is the first step's answer, no CG iteration; a
    changed state is solved afresh."""
    _, g = bed
    n = g.nlocal
    rng = np.random.default_rng(17)
    a, _ = g.pair_geometry()
    k = np.where(g.type == 1, 100.0, 30.0)
    net = thermal.ThermalNetwork(g.i, g.j, thermal.pair_conductance("zohdi", k[g.i], k[g.j], a, g.distance),
                                 wall_particles=g.walls["cold"].index,
                                 wall_conductance=np.full(len(g.walls["cold"].index), 3.0), wall_temperature=300.0)
    theta, capacity = rng.uniform(300.0, 900.0, n), g.mass[:n] * 100.0
    dt = 0.5 * float(np.min(capacity)) / float(np.max(net.conductance))
    rate, joule = rng.normal(0.0, 50.0, n), rng.uniform(0.0, 200.0, n)
    joule2 = joule * (1.0 + rng.uniform(-1e-3, 1e-3, n))
    kw = dict(phi=0.5, held=g.walls["hot"].index, held_temperature=1000.0)
    memo = {}
    first = trapezoidal_step_local(g, theta, capacity, dt, net, joule, rate, memo=memo, **kw)
    reused = trapezoidal_step_local(g, theta, capacity, dt, net, joule2, rate, memo=memo, **kw)
    fresh = trapezoidal_step_local(g, theta, capacity, dt, net, joule2, rate, **kw)
    by_tag = np.argsort(g.tag[:n])
    assert not np.array_equal(reused.theta, first.theta) and reused.iterations == fresh.iterations > 0
    for name in ("theta", "rate", "wall_power"):
        np.testing.assert_array_equal(getattr(reused, name)[by_tag], getattr(fresh, name)[by_tag])
    same = trapezoidal_step_local(g, theta, capacity, dt, net, joule2, rate, memo=memo, **kw)
    assert same.iterations == 0
    np.testing.assert_array_equal(same.theta[by_tag], fresh.theta[by_tag])
    warmer = theta + 1.0
    changed = trapezoidal_step_local(g, warmer, capacity, dt, net, joule2, rate, memo=memo, **kw)
    again = trapezoidal_step_local(g, warmer, capacity, dt, net, joule2, rate, **kw)
    assert changed.iterations > 0
    np.testing.assert_array_equal(changed.theta[by_tag], again.theta[by_tag])


def test_heat_step_without_its_rate_and_the_rate_later_are_bitwise_the_full_step(bed):
    """A trial step with ``rate=False`` (sinter/thermal's, whose rate is wanted only if it is
    accepted as it is) gives the full step's temperatures, and heat_rate_at gives its heat rate
    and wall power afterwards, per atom id bitwise; the compiled rate equals the numpy form's
    (fixes/local_solves.py heat_rate_local) to the rates' round-off."""
    from fixes.local_solves import heat_rate_at, heat_rate_local

    _, g = bed
    n = g.nlocal
    rng = np.random.default_rng(19)
    a, _ = g.pair_geometry()
    k = np.where(g.type == 1, 100.0, 30.0)
    cold = g.walls["cold"].index
    net = thermal.ThermalNetwork(g.i, g.j, thermal.pair_conductance("zohdi", k[g.i], k[g.j], a, g.distance),
                                 wall_particles=cold, wall_conductance=rng.uniform(1.0, 5.0, len(cold)),
                                 wall_temperature=rng.uniform(250.0, 350.0, len(cold)))
    theta, capacity = rng.uniform(300.0, 900.0, n), g.mass[:n] * 100.0
    dt = 0.5 * float(np.min(capacity)) / float(np.max(net.conductance))
    rate, joule = rng.normal(0.0, 50.0, n), rng.uniform(0.0, 200.0, n)
    kw = dict(phi=0.5, held=g.walls["hot"].index, held_temperature=1000.0)
    full = trapezoidal_step_local(g, theta, capacity, dt, net, joule, rate, **kw)
    trial = trapezoidal_step_local(g, theta, capacity, dt, net, joule, rate, rate=False, **kw)
    assert trial.rate is None and trial.wall_power is None
    later, walls = heat_rate_at(g, net, trial.theta, joule)
    by_tag = np.argsort(g.tag[:n])
    np.testing.assert_array_equal(trial.theta[by_tag], full.theta[by_tag])
    np.testing.assert_array_equal(later[by_tag], full.rate[by_tag])
    np.testing.assert_array_equal(walls[by_tag], full.wall_power[by_tag])
    assert np.count_nonzero(walls) > 0
    reference = heat_rate_local(g, trial.theta, net, joule)
    np.testing.assert_allclose(later[by_tag], reference[by_tag], rtol=0.0, atol=1e-9 * np.max(np.abs(reference)))


def test_heat_cg_without_its_true_residual_gives_the_same_answer(bed):
    """The compiled Jacobi CG with ``true_residual=False`` (the heat step's): the same iterate
    bitwise and the same iterations; its reported residual is the recurrence's, which the
    convergence test read (<= rtol), and within a factor 10 of the true one the default call
    forms (both near rtol); one reduction (and one product) fewer."""
    _, g = bed
    rng = np.random.default_rng(9)
    n = g.nlocal
    w = rng.uniform(0.5, 2.0, g.ncontacts)
    free = np.ones(n, dtype=bool)
    free[g.walls["hot"].index] = False
    extra = np.full(n, 0.3)
    from fixes.distributed import row_sum

    diagonal = row_sum(g, w) + extra
    b, x0 = np.where(free, rng.normal(size=n), 0.0), np.zeros(n)
    true = g.compiled_pcg(w, free, extra, diagonal, b, x0, 1e-10, 500)
    reductions = g.last_pcg["reductions"]
    fast = g.compiled_pcg(w, free, extra, diagonal, b, x0, 1e-10, 500, true_residual=False)
    np.testing.assert_array_equal(fast[0], true[0])
    assert fast[1] == true[1] == 0 and fast[2] == true[2] > 2
    assert fast[3] <= 1e-10 and true[3] <= 1e-9 and 0.1 < fast[3] / true[3] < 10.0
    assert g.last_pcg["reductions"] == reductions - 1
