"""Current models of fixes.electric against closed forms and conservation laws."""

import numpy as np
import pytest

from fixes import electric
from fixes.electric import _reduce_zohdi  # the reduced matrix, to bound errors rigorously
from fixes.linalg import SolverSettings

# The acceptance line for exact solves: direct LU of a well-conditioned chain loses a few
# ulps per particle, far below 1e-12 relative.
EXACT_RTOL = 1e-12
DIRECT = SolverSettings("direct")
# CG near round-off: the solve stops at ||r|| <= 1e-14 ||b||, so derived quantities (currents into a
# particle, total power) are good to ~1e-12 relative on the small graphs used here.
TIGHT_CG = SolverSettings("cg", rtol=1e-14)
SOLVERS = [DIRECT, TIGHT_CG]
# Paper's electrode current J* (A/m^2, docs/model.md sec. 7) and a second electrode value.
J_STAR = 1e5


def random_network(rng, n, mean_degree=6.0):
    """Contacts of a random geometric graph in the unit cube: each touching pair once, i < j."""
    points = rng.uniform(size=(n, 3))
    radius = (mean_degree / (n * 4.0 / 3.0 * np.pi)) ** (1.0 / 3.0)
    diff = points[:, None, :] - points[None, :, :]
    dist = np.linalg.norm(diff, axis=-1)
    i, j = np.nonzero(np.triu(dist < radius, k=1))
    return points, i, j


# ---------------------------------------------------------------------------------------------
# zohdi model


def chain_closed_form(areas, J_left, J_right):
    """Eq 44 chain: with areas A_k between particles k and k+1 the flux A_k (J_k - J_{k+1}) is the
    same through every contact, so J is linear in the cumulative resistance sum_{m<k} 1/A_m."""
    cumulative = np.concatenate([[0.0], np.cumsum(1.0 / areas)])
    return J_left + (J_right - J_left) * cumulative / cumulative[-1]


@pytest.mark.parametrize("solver", SOLVERS, ids=["direct", "cg"])
@pytest.mark.parametrize("areas", [np.full(9, 0.01), np.linspace(0.002, 0.03, 9) ** 1.5], ids=["equal", "unequal"])
def test_chain_closed_form(areas, solver):
    rng = np.random.default_rng(0)
    n = areas.size + 1
    i = np.arange(n - 1)
    j = i + 1
    flip = rng.uniform(size=i.size) < 0.5  # orientation of a contact must not matter
    i, j = np.where(flip, j, i), np.where(flip, i, j)
    J_left, J_right = J_STAR, -0.3 * J_STAR
    result = electric.zohdi_current(n, i, j, areas, [0, n - 1], [J_left, J_right], solver=solver)
    expected = chain_closed_form(areas, J_left, J_right)
    np.testing.assert_allclose(result.J, expected, rtol=0, atol=EXACT_RTOL * J_STAR)
    assert result.n_floating == 0
    if np.all(areas == areas[0]):  # equal areas: eq 44 collapses to the plain neighbour average
        np.testing.assert_allclose(result.J[1:-1], 0.5 * (result.J[:-2] + result.J[2:]), atol=EXACT_RTOL * J_STAR)


@pytest.mark.parametrize("solver", SOLVERS, ids=["direct", "cg"])
def test_maximum_principle_and_floating_clusters(solver):
    rng = np.random.default_rng(1)
    _, i, j = random_network(rng, 300)
    n_main = 300
    # Append a detached triangle and one isolated particle: 4 particles with no electrode path.
    i = np.concatenate([i, [n_main, n_main + 1, n_main]])
    j = np.concatenate([j, [n_main + 1, n_main + 2, n_main + 2]])
    n = n_main + 4
    area = rng.uniform(1e-4, 1e-2, i.size)
    electrodes = rng.choice(n_main, 12, replace=False)
    currents = rng.uniform(-J_STAR, J_STAR, electrodes.size)
    result = electric.zohdi_current(n, i, j, area, electrodes, currents, solver=solver)
    assert np.all(np.isfinite(result.J))
    # Particles of the random graph that happen to be in clusters without electrodes also float.
    reduced = _reduce_zohdi(n, i, j, area, electrodes, currents)
    assert result.n_floating == int(reduced.floating.sum()) >= 4
    assert np.all(result.floating[n_main:])
    assert np.all(result.J[result.floating] == 0.0)
    connected = ~result.floating
    # Maximum principle (discrete harmonic function): round-off margin of a few ulps of J*.
    margin = EXACT_RTOL * J_STAR
    assert np.all(result.J[connected] >= currents.min() - margin)
    assert np.all(result.J[connected] <= currents.max() + margin)
    np.testing.assert_allclose(result.J[electrodes], currents, rtol=0, atol=0)


def test_no_electrode_gives_zero_current_all_floating():
    result = electric.zohdi_current(3, [0, 1], [1, 2], [1.0, 1.0], np.zeros(0, dtype=int), np.zeros(0))
    assert result.n_floating == 3 and np.all(result.J == 0.0)


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_sparse_solve_equals_sweep_to_its_residual(scheme):
    rng = np.random.default_rng(2)
    points, i, j = random_network(rng, 200)
    area = rng.uniform(1e-4, 1e-2, i.size)
    bottom = np.flatnonzero(points[:, 0] < 0.1)
    top = np.flatnonzero(points[:, 0] > 0.9)
    electrodes = np.concatenate([bottom, top])
    currents = np.concatenate([np.full(bottom.size, J_STAR), np.full(top.size, -J_STAR)])
    sweep_rtol = 1e-9
    sweep = electric.zohdi_current_sweep(200, i, j, area, electrodes, currents, scheme=scheme, rtol=sweep_rtol)
    exact = electric.zohdi_current(200, i, j, area, electrodes, currents, solver=SolverSettings("cg", rtol=1e-13))
    assert sweep.residual <= sweep_rtol and exact.residual <= 1e-13
    assert sweep.iterations > exact.iterations
    # Both report the same residual measure.
    assert electric.zohdi_residual(200, i, j, area, electrodes, currents, sweep.J) == pytest.approx(sweep.residual)
    # Rigorous bound: ||J_sweep - J_exact|| <= ||A^-1|| (||r_sweep|| + ||r_exact||), r = b - A J.
    reduced = _reduce_zohdi(200, i, j, area, electrodes, currents)
    smallest_eigenvalue = np.linalg.eigvalsh(reduced.matrix.toarray())[0]
    b_norm = np.linalg.norm(reduced.rhs)
    bound = (sweep.residual + exact.residual) * b_norm / smallest_eigenvalue
    assert np.linalg.norm(sweep.J - exact.J) <= bound
    assert np.array_equal(sweep.floating, exact.floating)


def test_warm_start_reduces_iterations():
    rng = np.random.default_rng(4)
    points, i, j = random_network(rng, 400)
    area = rng.uniform(1e-4, 1e-2, i.size)
    electrodes = np.concatenate([np.flatnonzero(points[:, 0] < 0.1), np.flatnonzero(points[:, 0] > 0.9)])
    currents = np.where(points[electrodes, 0] < 0.5, J_STAR, 0.0)
    cold = electric.zohdi_current(400, i, j, area, electrodes, currents)
    perturbed = area * (1.0 + 0.01 * rng.uniform(size=area.size))  # the next step's contacts
    warm = electric.zohdi_current(400, i, j, perturbed, electrodes, currents, x0=cold.J)
    fresh = electric.zohdi_current(400, i, j, perturbed, electrodes, currents)
    assert warm.iterations < fresh.iterations
    np.testing.assert_allclose(warm.J, fresh.J, rtol=0, atol=1e-9 * J_STAR)


# ---------------------------------------------------------------------------------------------
# kirchhoff model


def kcl_imbalance(result, n, i, j, anode_p, cathode_p):
    """Net current into every particle (A): contacts + anode inflow - cathode outflow."""
    net = np.bincount(j, result.contact_current, n) - np.bincount(i, result.contact_current, n)
    net += np.bincount(anode_p, result.anode_current, n) - np.bincount(cathode_p, result.cathode_current, n)
    return net


@pytest.mark.parametrize("solver", SOLVERS, ids=["direct", "cg"])
def test_series_chain(solver):
    g = np.array([2.0, 0.5, 1.0, 4.0])  # contact conductances (S)
    g_anode, g_cathode = 3.0, 0.25
    n = g.size + 1
    i = np.arange(n - 1)
    j = i + 1
    R_total = 1 / g_anode + np.sum(1 / g) + 1 / g_cathode
    current = 7.0
    res = electric.kirchhoff_current(n, i, j, g, [0], [g_anode], [n - 1], [g_cathode], total_current=current,
                                     solver=solver)
    assert res.percolating and res.n_floating == 0
    assert res.resistance == pytest.approx(R_total, rel=EXACT_RTOL)
    assert res.voltage == pytest.approx(current * R_total, rel=EXACT_RTOL)
    np.testing.assert_allclose(res.contact_current, current, rtol=EXACT_RTOL)
    np.testing.assert_allclose(res.particle_current, current, rtol=EXACT_RTOL)
    # Heat per particle: half of each adjacent contact's I^2/g, all of its electrode contact's.
    contact_heat = current**2 / g
    expected = np.zeros(n)
    expected[:-1] += 0.5 * contact_heat
    expected[1:] += 0.5 * contact_heat
    expected[0] += current**2 / g_anode
    expected[-1] += current**2 / g_cathode
    np.testing.assert_allclose(res.joule_heat, expected, rtol=EXACT_RTOL)
    # Potential drops along the chain: phi_0 = V - I/g_anode, then -I/g_k per contact.
    expected_phi = res.voltage - current / g_anode - current * np.concatenate([[0.0], np.cumsum(1 / g)])
    np.testing.assert_allclose(res.potential, expected_phi, rtol=0, atol=EXACT_RTOL * res.voltage)


@pytest.mark.parametrize("solver", SOLVERS, ids=["direct", "cg"])
def test_parallel_branches(solver):
    # Branch k: anode -> particle 2k -> particle 2k+1 -> cathode.
    g_mid = np.array([1.0, 0.2, 5.0])
    g_in = np.array([2.0, 1.0, 0.5])
    g_out = np.array([0.7, 3.0, 1.5])
    branches = g_mid.size
    n = 2 * branches
    i = 2 * np.arange(branches)
    j = i + 1
    R_branch = 1 / g_in + 1 / g_mid + 1 / g_out
    R_total = 1 / np.sum(1 / R_branch)
    V = 12.0
    res = electric.kirchhoff_current(n, i, j, g_mid, i, g_in, j, g_out, voltage=V, solver=solver)
    assert res.resistance == pytest.approx(R_total, rel=EXACT_RTOL)
    np.testing.assert_allclose(res.contact_current, V / R_branch, rtol=EXACT_RTOL)
    assert res.total_current == pytest.approx(V / R_total, rel=EXACT_RTOL)
    assert np.sum(res.joule_heat) == pytest.approx(V**2 / R_total, rel=EXACT_RTOL)


@pytest.mark.parametrize("solver", SOLVERS, ids=["direct", "cg"])
@pytest.mark.parametrize("mode", ["galvanostatic", "potentiostatic"])
def test_random_network_conservation_and_power(solver, mode):
    rng = np.random.default_rng(5)
    n_main = 250
    points, i, j = random_network(rng, n_main)
    # A detached pair far from both electrodes: floating, zero potential, counted.
    i = np.concatenate([i, [n_main]])
    j = np.concatenate([j, [n_main + 1]])
    n = n_main + 2
    sigma = rng.uniform(0.05, 0.2, n)
    a = rng.uniform(1e-3, 2e-2, i.size)
    g = electric.holm_conductance(sigma[i], sigma[j], a)
    anode_p = np.flatnonzero(points[:, 0] < 0.1)
    cathode_p = np.flatnonzero(points[:, 0] > 0.9)
    g_a = electric.electrode_conductance(sigma[anode_p], rng.uniform(1e-3, 2e-2, anode_p.size))
    g_c = electric.electrode_conductance(sigma[cathode_p], rng.uniform(1e-3, 2e-2, cathode_p.size))
    drive = {"total_current": 3.0} if mode == "galvanostatic" else {"voltage": 40.0}
    res = electric.kirchhoff_current(n, i, j, g, anode_p, g_a, cathode_p, g_c, solver=solver, **drive)
    assert res.percolating
    assert res.n_floating >= 2 and np.all(res.floating[n_main:])
    assert np.all(res.potential[res.floating] == 0.0) and np.all(res.particle_current[res.floating] == 0.0)
    # Kirchhoff's current law at every particle, relative to the total current.
    imbalance = kcl_imbalance(res, n, i, j, anode_p, cathode_p)
    assert np.max(np.abs(imbalance)) <= EXACT_RTOL * res.total_current
    assert np.sum(res.cathode_current) == pytest.approx(res.total_current, rel=EXACT_RTOL)
    power = np.sum(res.joule_heat)
    if mode == "galvanostatic":
        assert res.total_current == pytest.approx(3.0, rel=EXACT_RTOL)
        assert power == pytest.approx(3.0**2 * res.resistance, rel=EXACT_RTOL)
    else:
        assert power == pytest.approx(40.0**2 / res.resistance, rel=EXACT_RTOL)
    assert np.all(res.potential >= -EXACT_RTOL * res.voltage)
    assert np.all(res.potential <= res.voltage * (1 + EXACT_RTOL))


def test_holm_conductance_harmonic_mean():
    np.testing.assert_allclose(electric.holm_conductance(0.1, 0.1, 0.02), 2 * 0.1 * 0.02, rtol=EXACT_RTOL)
    np.testing.assert_allclose(electric.holm_conductance(0.1, 0.3, 0.02), 2 * 0.15 * 0.02, rtol=EXACT_RTOL)
    np.testing.assert_allclose(electric.holm_conductance(0.1, 0.0, 0.02), 0.0)


def test_non_percolating_network():
    # Particle 0 touches the anode, particle 1 the cathode, no contact between them.
    i = np.zeros(0, dtype=int)
    res = electric.kirchhoff_current(2, i, i, np.zeros(0), [0], [1.0], [1], [1.0], total_current=1.0)
    assert not res.percolating and res.resistance == np.inf and res.voltage == np.inf
    assert res.total_current == 0.0 and np.all(res.joule_heat == 0.0) and res.n_floating == 0
    pot = electric.kirchhoff_current(2, i, i, np.zeros(0), [0], [1.0], [1], [1.0], voltage=5.0, solver=DIRECT)
    np.testing.assert_allclose(pot.potential, [5.0, 0.0], rtol=EXACT_RTOL)
    assert pot.total_current == pytest.approx(0.0, abs=EXACT_RTOL)


def test_kirchhoff_warm_start():
    rng = np.random.default_rng(6)
    points, i, j = random_network(rng, 400)
    g = rng.uniform(0.1, 1.0, i.size)
    anode_p = np.flatnonzero(points[:, 0] < 0.1)
    cathode_p = np.flatnonzero(points[:, 0] > 0.9)
    first = electric.kirchhoff_current(400, i, j, g, anode_p, 1.0, cathode_p, 1.0, total_current=1.0)
    g2 = g * (1 + 0.01 * rng.uniform(size=g.size))
    warm = electric.kirchhoff_current(400, i, j, g2, anode_p, 1.0, cathode_p, 1.0, total_current=1.0,
                                      x0=first.unit_potential)
    cold = electric.kirchhoff_current(400, i, j, g2, anode_p, 1.0, cathode_p, 1.0, total_current=1.0)
    assert warm.iterations < cold.iterations
    assert warm.resistance == pytest.approx(cold.resistance, rel=1e-10)


# ---------------------------------------------------------------------------------------------
# Joule heat and conductivity laws


def test_zohdi_joule_heat_eq_35():
    R = 0.075
    volume = 4 / 3 * np.pi * R**3
    H = electric.zohdi_joule_heat(np.array([J_STAR, 0.0, 2 * J_STAR]), 0.1, volume, 0.5)
    np.testing.assert_allclose(H, 0.5 * np.array([1, 0, 4]) * J_STAR**2 / 0.1 * volume, rtol=EXACT_RTOL)
    assert electric.zohdi_joule_heat(J_STAR, 0.0, volume, 0.5) == 0.0


def test_conductivity_laws():
    theta = np.array([0.0, 300.0, 500.0, 700.0, 1e5])
    np.testing.assert_array_equal(electric.ConstantConductivity(0.1)(theta), 0.1)
    sigmoid = electric.SigmoidConductivity(sigma_ref=0.1, theta_ref=500.0, K1=-0.5, gamma1=20.0)
    values = sigmoid(theta)
    assert values[2] == pytest.approx(0.1 * (1 - 0.25), rel=EXACT_RTOL)  # midpoint: 1 + K1/2
    assert values[-1] == pytest.approx(0.05, rel=EXACT_RTOL)  # saturation sigma_ref (1 + K1)
    assert values[0] == pytest.approx(0.1, rel=1e-8)  # e^-20 away from sigma_ref
    assert np.all(np.diff(values) <= 0) and np.all(np.isfinite(sigmoid(np.array([-1e9, 1e9]))))
    table = electric.TabulatedConductivity(theta=(300.0, 600.0, 900.0), sigma=(0.1, 0.2, 0.05))
    np.testing.assert_allclose(table(np.array([0.0, 450.0, 750.0, 2000.0])), [0.1, 0.15, 0.125, 0.05],
                               rtol=EXACT_RTOL)
    with pytest.raises(ValueError):
        electric.TabulatedConductivity(theta=(300.0, 200.0), sigma=(0.1, 0.2))


def test_rtol_auto_follows_the_staggers_smallest_tol():
    """``rtol auto`` (the default): the CG's target is RTOL_PER_TOL times the smallest TOL of
    sinter/stagger (tol and every tol_NAME), never below RTOL_FLOOR; a number is taken as given."""
    from coupler.coupling.settings import DEFAULT_TOL, StaggerSettings
    from coupler.script import Where
    from fixes.fix_electric import PAPER_TOL, RTOL_FLOOR, RTOL_PER_TOL, ElectricFix

    assert PAPER_TOL == DEFAULT_TOL   # fixes/ keeps its own copy of the paper's TOL
    words = "model zohdi electrode bottom 1e5 electrode top 0 sigma 0.1 absorption 0.5".split()
    for extra in ([], ["rtol", "auto"]):
        fx = ElectricFix("cur", "all", words + extra, Where("in.x", 1))
        assert fx.solver_rtol(StaggerSettings()) == RTOL_PER_TOL * DEFAULT_TOL == pytest.approx(5e-8, rel=1e-12)
        assert fx.solver_rtol(StaggerSettings(tol=1e-3, tolerances={"theta": 2e-6})) == RTOL_PER_TOL * 2e-6
        assert fx.solver_rtol(StaggerSettings(tol=1e-8)) == RTOL_FLOOR   # the accuracy study's tight runs
    fx = ElectricFix("cur", "all", words + ["rtol", "1e-6"], Where("in.x", 1))
    assert fx.solver_rtol(StaggerSettings(tol=1e-8)) == 1e-6
