"""The current (eq 42, Kirchhoff) and the heat (eq 36) solved on rank-local rows.

The same equations as fixes.electric and fixes.thermal (their docstrings hold the model), on
a rank-local graph ``g`` (coupler.graph.LocalGraph; the conventions of fixes.distributed): per
atom arrays are the rank's own atoms (nlocal) unless named ``*_slots`` (own + ghost slots);
per-contact arrays follow ``g.i``, ``g.j``; wall and electrode contacts are own atom indices.
Every function is collective. Solves are fixes.distributed.pcg with a block preconditioner the
caller keeps (one per fix and system), warm-started from the caller's last solution.
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from fixes.distributed import BlockPreconditioner, RowLaplacian, cluster_max, pcg, row_sum
from fixes.electric import _pinned_values
from fixes.linalg import PatternCache

__all__ = ["nothing_to_solve", "LocalCurrent", "zohdi_current_local", "LocalKirchhoff", "kirchhoff_current_local",
           "laplacian_local", "heat_rate_local", "heat_rate_at", "trapezoidal_step_local"]


@dataclass(frozen=True)
class LocalCurrent:
    """Eq 42 on own rows.

    Parameters
    ----------
    J : ndarray, shape (nlocal,)
        Current magnitude (A/m^2).
    n_floating : int
        Particles over all ranks with no path to an electrode (J = 0).
    iterations : int
        CG iterations.
    residual : float
        Relative residual of the free rows (dimensionless).
    open_circuit : bool
        ``closed``: no cluster touches two electrodes (nothing solved, J = 0).
    """

    J: np.ndarray
    n_floating: int
    iterations: int
    residual: float
    open_circuit: bool = False


def zohdi_current_local(g, area, electrodes, *, closed: bool, x0=None, rtol: float = 1e-12,
                        preconditioner: BlockPreconditioner | None = None,
                        patterns: PatternCache | None = None, memo: dict | None = None) -> LocalCurrent:
    """Eq 42: sum_j (J_i - J_j) A_ij = 0 on free particles, J = J* on those touching an
    electrode (a particle touching several takes their mean); clusters with no electrode (with
    ``closed``: touching fewer than two electrodes) carry none.

    Parameters
    ----------
    g : LocalGraph
    area : ndarray, shape (m,)
        A_ij (m^2, eq 11).
    electrodes : list of (ndarray of int, float)
        Per electrode: the own atoms touching it and its J* (A/m^2).
    closed : bool
        ``circuit closed``.
    x0 : ndarray, shape (nlocal,), optional
        Warm start (A/m^2).
    rtol : float
        CG's relative residual target.
    preconditioner : BlockPreconditioner or str, optional
        A Python block preconditioner, or a compiled one by name (fixes.distributed.pcg).
    patterns : PatternCache, optional
    memo : dict, optional
        The caller's memory of the cluster search (fixes.distributed.cluster_max).

    Returns
    -------
    LocalCurrent
    """
    touch = np.zeros((g.nlocal, len(electrodes)))
    for k, (index, _) in enumerate(electrodes):
        touch[index, k] = 1.0
    reached = cluster_max(g, area > 0.0, touch, memo)
    needed = 2 if closed else 1
    reaches = _columns(np.add, reached) >= needed
    index = np.concatenate([ix for ix, _ in electrodes]) if electrodes else np.zeros(0, dtype=np.int64)
    value = np.concatenate([np.full(len(ix), J, dtype=float) for ix, J in electrodes]) if electrodes else np.zeros(0)
    live = reaches[index]
    pinned, J = _pinned_values(g.nlocal, index[live], value[live])
    (n_floating, n_live) = g.allsum([np.count_nonzero(~reaches), np.count_nonzero(live)])
    if n_live == 0:
        return LocalCurrent(np.zeros(g.nlocal), int(n_floating), 0, 0.0, open_circuit=True)
    free = reaches & ~pinned
    # right-hand side -L_FP J_P: the pinned neighbours' currents through the contacts; with the
    # plugin in one compiled pass with the degrees (the operator's diagonal)
    if hasattr(getattr(g, "exchange", None), "adjacency_degree"):
        rhs, degree = g.exchange.adjacency_degree(g.i, g.j, area, J, g.n, mode=g.exchange.exchange_mode(g))
        op = RowLaplacian(g, area, free, patterns=patterns, degree=degree)
    else:
        pinned_slots = g.spread(J)
        rhs = row_sum(g, area * pinned_slots[g.j], area * pinned_slots[g.i])
        op = RowLaplacian(g, area, free, patterns=patterns)
    res = pcg(op, rhs, x0=x0, preconditioner=preconditioner, rtol=rtol)
    J = np.where(free, res.x, J)
    return LocalCurrent(J, int(n_floating), res.iterations, res.residual)


@dataclass(frozen=True)
class LocalKirchhoff:
    """The Kirchhoff network on own rows (cathode at 0 V); see fixes.electric.KirchhoffCurrent.

    Parameters
    ----------
    potential, unit_potential, particle_current, joule_heat : ndarray, shape (nlocal,)
        V, V/V, A, W.
    total_current, voltage, resistance : float
        A, V, Ohm (inf when not percolating).
    n_floating : int
        Particles with no path to either electrode (all ranks).
    percolating : bool
    iterations : int
    residual : float
    """

    potential: np.ndarray
    unit_potential: np.ndarray
    particle_current: np.ndarray
    joule_heat: np.ndarray
    total_current: float
    voltage: float
    resistance: float
    n_floating: int
    percolating: bool
    iterations: int
    residual: float


def kirchhoff_current_local(g, conductance, anode, g_anode, cathode, g_cathode, *, total_current=None,
                            voltage=None, x0=None, rtol: float = 1e-12,
                            preconditioner: BlockPreconditioner | None = None,
                            patterns: PatternCache | None = None, memo: dict | None = None) -> LocalKirchhoff:
    """Nodal analysis between two ideal electrodes (fixes.electric.kirchhoff_current) on own rows.

    Parameters
    ----------
    g : LocalGraph
    conductance : ndarray, shape (m,)
        g_ij (S).
    anode, cathode : ndarray of int
        Own atoms touching each electrode, one entry per contact.
    g_anode, g_cathode : ndarray
        Their contact conductances (S).
    total_current, voltage : float, optional
        Exactly one: galvanostatic (A) or potentiostatic (V).
    x0 : ndarray, shape (nlocal,), optional
        Warm start of the unit problem (V/V).
    rtol : float
    preconditioner : BlockPreconditioner or str, optional
        A Python block preconditioner, or a compiled one by name (fixes.distributed.pcg).
    patterns : PatternCache, optional
    memo : dict, optional
        The caller's memory of the cluster search (fixes.distributed.cluster_max).

    Returns
    -------
    LocalKirchhoff
    """
    if (total_current is None) == (voltage is None):
        raise ValueError("give exactly one of total_current (galvanostatic) or voltage (potentiostatic)")
    n = g.nlocal
    g_anode = np.asarray(g_anode, dtype=float)
    g_cathode = np.asarray(g_cathode, dtype=float)
    touch = np.zeros((n, 2))
    touch[anode[g_anode > 0], 0] = 1.0
    touch[cathode[g_cathode > 0], 1] = 1.0
    reached = cluster_max(g, conductance > 0.0, touch, memo)
    reaches = _columns(np.maximum, reached) > 0.0
    percolating = g.allmax(float(np.any(_columns(np.minimum, reached) > 0.0))) > 0.0
    electrode_diagonal = (np.bincount(anode, weights=g_anode, minlength=n)
                          + np.bincount(cathode, weights=g_cathode, minlength=n)).astype(float)
    rhs = np.bincount(anode, weights=g_anode, minlength=n).astype(float)
    op = RowLaplacian(g, conductance, reaches, extra=electrode_diagonal, patterns=patterns)
    res = pcg(op, rhs, x0=x0, preconditioner=preconditioner, rtol=rtol)
    unit = np.where(reaches, res.x, 0.0)
    unit_total, n_floating = g.allsum([np.sum(g_anode * (1.0 - unit[anode])), np.count_nonzero(~reaches)])
    resistance = 1.0 / unit_total if percolating and unit_total > 0 else np.inf
    if voltage is not None:
        applied = float(voltage)
    else:
        applied = float(total_current) * resistance if percolating else np.inf
    scale = applied if np.isfinite(applied) else 0.0
    potential = scale * unit
    phi_slots = g.spread(potential)
    dphi = phi_slots[g.i] - phi_slots[g.j]
    through = np.abs(conductance * dphi)
    anode_drop = np.where(g_anode > 0.0, scale - potential[anode], 0.0)
    anode_current = g_anode * anode_drop
    cathode_current = g_cathode * potential[cathode]
    particle_current = 0.5 * (row_sum(g, through) + np.bincount(anode, weights=np.abs(anode_current), minlength=n)
                              + np.bincount(cathode, weights=np.abs(cathode_current), minlength=n))
    contact_heat = 0.5 * conductance * dphi * dphi
    joule = (row_sum(g, contact_heat) + np.bincount(anode, weights=g_anode * anode_drop**2, minlength=n)
             + np.bincount(cathode, weights=g_cathode * potential[cathode] ** 2, minlength=n))
    (total,) = g.allsum([np.sum(anode_current)])
    return LocalKirchhoff(potential, unit, particle_current, joule, float(total), applied, resistance,
                          int(n_floating), bool(percolating), res.iterations, res.residual)


def _columns(ufunc, values: np.ndarray) -> np.ndarray:
    """``ufunc.reduce(values, axis=1)`` of an (n, k) array with a few columns (k electrodes),
    column by column: numpy's reduction over a short inner axis costs ~7x as much at 1e4 rows."""
    out = values[:, 0].copy()
    for c in range(1, values.shape[1]):
        ufunc(out, values[:, c], out=out)
    return out


def laplacian_local(g, w, theta) -> np.ndarray:
    """(L theta)_i = sum_j w_ij (theta_i - theta_j) on own rows (collective).

    Parameters
    ----------
    g : LocalGraph
    w : ndarray, shape (m,)
        Contact weights (e.g. conductances G_ij, W/K).
    theta : ndarray, shape (nlocal,)

    Returns
    -------
    ndarray, shape (nlocal,)
    """
    return g.fold(g.laplacian(w, g.spread(theta))).copy()


def heat_rate_local(g, theta, network, joule) -> np.ndarray:
    """(Q + H)_i (W, eq 31) on own rows: conduction (eq 34) + walls + Joule heat (collective).

    Parameters
    ----------
    g : LocalGraph
    theta : ndarray, shape (nlocal,)
        K.
    network : fixes.thermal.ThermalNetwork
        Local contacts' conductances; wall contacts of own atoms.
    joule : ndarray, shape (nlocal,)
        W.

    Returns
    -------
    ndarray, shape (nlocal,)
    """
    return -laplacian_local(g, network.conductance, theta) + network.wall_power(theta) + joule


def trapezoidal_step_local(g, theta_now, heat_capacity, dt, network, joule_next, rate_now, *, phi=0.5,
                           held=(), held_temperature=0.0, rtol: float = 1e-12,
                           preconditioner: BlockPreconditioner | None = None,
                           patterns: PatternCache | None = None, compiled: bool = True, memo: dict | None = None,
                           rate: bool = True, skip_when_nothing: bool = False):
    """One step of eq 36 on own rows (fixes.thermal.trapezoidal_step: the same increment form,
    so the solver's tolerance is relative to the heat moved).

    With the Jacobi preconditioner (``preconditioner`` None or "jacobi") and the plugin's
    kernels at hand the step runs compiled: its operator and right-hand side in one call, the
    graph's compiled CG, the new state in one call (fixes/plugin/sinter_kernels.h
    sinter_trapezoid_prepare/finish: the same operations); ``compiled=False`` runs this numpy
    form, the reference tests/test_kernels.py compares it with per atom id.

    With ``memo`` (a dict the caller keeps, compiled step only) a step on the same network object
    from bitwise the same state (theta^n, held particles and value, m C / dt, (Q + H)^n, phi,
    rtol) as the last step remembered there reuses that step's diagonal and heat rate at theta*
    (rate_base): only the right-hand side changes with the Joule heat, two passes over the
    contacts and their exchanges fewer, the same bits as a fresh step; with the same Joule heat too it is that step
    (no solve). sinter/thermal's re-solve at an accepted state with the re-solved current
    (fixes/fix_thermal.py) is such a step. Collective: the ranks agree on the reuse (one
    reduction).

    Parameters
    ----------
    g : LocalGraph
    theta_now, heat_capacity, joule_next, rate_now : ndarray, shape (nlocal,)
        theta^n (K), m C (J/K), H^{n+1} (W), (Q + H)^n (W).
    dt : float
        s.
    network : fixes.thermal.ThermalNetwork
        The network at t + dt (local contacts, own wall contacts).
    phi : float
        Trapezoidal weight.
    held : ndarray of int
        Own atoms held at ``held_temperature`` (K).
    held_temperature : float or ndarray
    rtol : float
    preconditioner : BlockPreconditioner or str, optional
        A Python block preconditioner, or a compiled one by name (fixes.distributed.pcg).
    patterns : PatternCache, optional
    compiled : bool
        Use the compiled step when it applies (see above).
    memo : dict, optional
        The caller's memory of the last compiled step (see above). It keeps references to the
        arrays passed (theta_now, rate_now, joule_next) and returned: the caller changes none
        of them in place while it keeps the memo.
    rate : bool
        False: the compiled step leaves out (Q + H)^{n+1} and the wall power (``rate`` and
        ``wall_power`` None; a pass over the contacts and two exchanges fewer): for a trial whose
        rate may never be wanted (:func:`heat_rate_at` gives it, bitwise the same).
    skip_when_nothing : bool
        True: None when :func:`nothing_to_solve` (with ``rate_now``, ``joule_next``,
        ``network``, ``held_temperature``) says eq 36 leaves every temperature as it is; on
        the compiled step its reduction is the reuse agreement's (one rendezvous, not two).

    Returns
    -------
    fixes.thermal.ThermalStep or None
        None only with ``skip_when_nothing``.
    """
    from fixes.thermal import ThermalStep

    if not 0.0 <= phi <= 1.0:
        raise ValueError("phi must lie in [0, 1]")
    if not dt > 0.0:
        raise ValueError("dt must be positive")
    n = g.nlocal
    capacity_rate = np.asarray(heat_capacity, dtype=float) / dt
    is_held = np.zeros(n, dtype=bool)
    held = np.asarray(held, dtype=np.int64)
    is_held[held] = True
    theta_star = np.array(theta_now, dtype=float)
    theta_star[held] = held_temperature
    free = ~is_held
    kernels = getattr(g, "exchange", None)
    nothing = (_nothing_to_solve_local(theta_now, rate_now, joule_next, network, held_temperature)
               if skip_when_nothing else None)
    if compiled and preconditioner in (None, "jacobi") and hasattr(kernels, "trapezoid_prepare"):
        return _compiled_trapezoidal_step(g, kernels, theta_now, theta_star, is_held, capacity_rate, network,
                                          joule_next, rate_now, phi, rtol, memo, rate, nothing)
    if nothing is not None and _nothing_to_solve_answer(g.allmax(nothing)):
        return None
    op = RowLaplacian(g, phi * np.asarray(network.conductance, dtype=float), free,
                      extra=phi * network.wall_diagonal(n) + capacity_rate, patterns=patterns)
    rate_star = heat_rate_local(g, theta_star, network, joule_next)
    rhs = np.where(free, (1.0 - phi) * rate_now + phi * rate_star, 0.0)
    predictor = np.divide(rate_now, capacity_rate, out=np.zeros(n), where=capacity_rate > 0)
    res = pcg(op, rhs, x0=predictor, preconditioner=preconditioner, rtol=rtol)
    theta_next = theta_star.copy()
    theta_next[free] += res.x[free]
    rate = heat_rate_local(g, theta_next, network, joule_next)
    return ThermalStep(theta=theta_next, rate=rate, wall_power=network.wall_power(theta_next),
                       iterations=res.iterations, residual=res.residual)


def _compiled_trapezoidal_step(g, kernels, theta_now, theta_star, is_held, capacity_rate, network, joule_next,
                               rate_now, phi, rtol, memo=None, with_rate=True, nothing=None):
    """trapezoidal_step_local in the plugin: its operator and right-hand side, the compiled
    Jacobi CG (the graph's, as fixes.distributed.pcg calls it), the new state; the same
    operations as the numpy form (collective). ``memo``: see trapezoidal_step_local;
    ``nothing``: this rank's values of the nothing-to-solve test (None: no test), reduced with
    the reuse agreement; None is returned when there is nothing to solve (the memo untouched)."""
    from fixes.thermal import ThermalStep

    index = np.asarray(network.wall_particles, dtype=np.int64)
    t_wall = np.broadcast_to(np.asarray(network.wall_temperature, dtype=float), index.shape)
    network_args = (g.i, g.j, network.conductance, g.n, index, network.wall_conductance, t_wall, is_held)
    mode = g.exchange.exchange_mode(g)   # the kernels' ghost exchanges (the CG decides the same for g)
    state = (theta_now, theta_star, is_held, capacity_rate, rate_now)
    kept, free_max, nothing = _kept_step(g, memo, network, state, joule_next, phi, rtol,
                                         float(np.count_nonzero(~is_held)), nothing)
    if nothing is not None and _nothing_to_solve_answer(nothing):
        return None
    if kept is None and memo:   # another step: the last one's arrays go before this one's are made
        memo.clear()
    if kept is not None and kept.get("step") is not None:   # the same step: its answer
        step = kept["step"]
        rate, walls = step.rate, step.wall_power
        if with_rate and rate is None:
            rate, walls = heat_rate_at(g, network, step.theta, joule_next)
        return ThermalStep(theta=step.theta.copy(), rate=None if rate is None else rate.copy(),
                           wall_power=None if walls is None else walls.copy(), iterations=0, residual=step.residual)
    if kept is not None:   # the same operator and theta*: only the Joule heat's part of the rhs
        extra, diagonal, x0, base = kept["extra"], kept["diagonal"], kept["x0"], kept["base"]
        # phi G as trapezoid_prepare forms it: not kept, it is as large as the contact list
        w = phi * np.asarray(network.conductance, dtype=float)
        if mode == kernels.EXCHANGE_MODES["none"]:   # no ghost slot is read: as trapezoid_prepare, no exchange
            slots = np.empty(g.n)
            slots[:g.nlocal] = theta_star
        else:   # theta* per slot (every ghost, so also the direct halo's), as trapezoid_prepare fills it
            slots = g.spread(theta_star)
        # trapezoid_prepare's operations on these numbers (rate* = base + H, then the rhs)
        rhs = np.where(is_held, 0.0, (1.0 - phi) * rate_now + phi * (base + joule_next))
    else:
        w, extra, diagonal, rhs, x0, slots, base = kernels.trapezoid_prepare(
            *network_args, theta_star, capacity_rate, theta_now, rate_now, joule_next, phi, mode=mode)
    if kept is not None:   # the same held particles on every rank: the same cap
        maxiter = kept["maxiter"]
    else:   # the largest free count over the ranks (the same cap on every rank)
        maxiter = max(100, 10 * int(free_max))
    # the residual reported is the recurrence's the convergence test read: the true residual's
    # product and reduction (a quarter of a two-iteration solve's products) are not paid
    x, status, iterations, residual = g.compiled_pcg(w, ~is_held, extra, diagonal, rhs, x0, rtol, maxiter,
                                                     true_residual=False)
    if status == 2:
        raise RuntimeError("distributed CG broke down (p.Ap <= 0); is the matrix SPD?")
    if status == 1:
        raise RuntimeError(f"distributed CG did not reach rtol={rtol:g} in {maxiter} iterations "
                           f"(residual {residual:.3g})")
    theta, rate, walls = kernels.trapezoid_finish(*network_args, joule_next, x, slots, with_rate=with_rate, mode=mode)
    step = ThermalStep(theta=theta, rate=rate, wall_power=walls, iterations=iterations, residual=residual)
    if memo is not None:   # references, not copies: the inputs are the caller's and not changed
        memo.clear()
        memo.update(network=weakref.ref(network), phi=phi, rtol=rtol, state=state, joule=joule_next,
                    extra=extra, diagonal=diagonal, x0=x0, base=base, maxiter=maxiter, step=step)
    return step


def _kept_step(g, memo, network, state, joule, phi, rtol, free, nothing=None):
    """What of the step remembered in ``memo`` serves this one (collective): None (nothing),
    the memo without its ``step`` (the same operator and state, another Joule heat), or the
    memo (the same step); the largest of ``free`` (this rank's free particles) over the
    ranks, the CG's iteration cap; and the maxima of ``nothing`` (the nothing-to-solve test's
    values, or None). Every rank remembers the same calls, so whether to ask is the same on
    every rank; the answers are agreed by one reduction (one rendezvous, not three)."""
    tail = [] if nothing is None else list(nothing)
    if not memo:
        reduced = g.allmax([free] + tail)
        return None, float(reduced[0]), (reduced[1:] if tail else None)
    same_state = (memo["network"]() is network and memo["phi"] == phi and memo["rtol"] == rtol
                  and all(a.shape == b.shape and np.array_equal(a, b) for a, b in zip(state, memo["state"])))
    same_joule = same_state and np.array_equal(joule, memo["joule"])
    reduced = g.allmax([float(not same_state), float(not same_joule), free] + tail)
    state_differs, joule_differs, free_max = reduced[:3]
    rest = reduced[3:] if tail else None
    if state_differs > 0.0:
        return None, free_max, rest
    if joule_differs > 0.0:
        return {key: value for key, value in memo.items() if key != "step"}, free_max, rest
    return memo, free_max, rest


def heat_rate_at(g, network, theta, joule):
    """(Q + H)_i (W, eq 31) and the walls' part (W) on own rows at the own temperatures theta:
    compiled when the plugin is at hand (the operations of the heat step's own rate, so bitwise
    the rate a step with ``rate=True`` returns), else :func:`heat_rate_local` (collective).

    Parameters
    ----------
    g : LocalGraph
    network : fixes.thermal.ThermalNetwork
    theta, joule : ndarray, shape (nlocal,)
        K, W.

    Returns
    -------
    rate, wall_power : ndarray, shape (nlocal,)
    """
    kernels = getattr(g, "exchange", None)
    if not hasattr(kernels, "heat_rate"):
        return heat_rate_local(g, theta, network, joule), network.wall_power(theta)
    index = np.asarray(network.wall_particles, dtype=np.int64)
    t_wall = np.broadcast_to(np.asarray(network.wall_temperature, dtype=float), index.shape)
    return kernels.heat_rate(g.i, g.j, network.conductance, g.n, index, network.wall_conductance, t_wall, joule, theta,
                             mode=g.exchange.exchange_mode(g))


def nothing_to_solve(theta, rate, heat, network, held_temperature, allmax=None) -> bool:
    """Whether eq 36 would leave every temperature as it is: uniform temperatures, no heat
    rate, no Joule heat, and every held particle and wall at that same temperature.

    Parameters
    ----------
    theta, rate, heat : ndarray
        Temperatures (K), (Q + H)^n (W), H^{n+1} (W) of the particles.
    network : fixes.thermal.ThermalNetwork
        Its conducting walls' temperatures (K).
    held_temperature : ndarray
        The held particles' temperatures (K).
    allmax : callable, optional
        The maxima over ranks of an array (a LocalGraph's ``allmax``; None: one process).

    Returns
    -------
    bool
    """
    local = _nothing_to_solve_local(theta, rate, heat, network, held_temperature)
    return _nothing_to_solve_answer(local if allmax is None else allmax(local))


def _nothing_to_solve_local(theta, rate, heat, network, held_temperature) -> np.ndarray:
    """This rank's five values of :func:`nothing_to_solve`'s max reduction."""
    source = float(np.asarray(heat).any() or np.asarray(rate).any())   # a nonzero (or NaN) value
    if source > 0.0:   # the answer is False whatever the rest: the same reduction, unread values
        return np.array([0.0, 0.0, 0.0, 0.0, source])
    t_wall = np.broadcast_to(np.asarray(network.wall_temperature, dtype=float), network.wall_particles.shape)
    boundary = np.concatenate([np.atleast_1d(np.asarray(held_temperature, dtype=float)), t_wall])
    theta = np.asarray(theta, dtype=float)
    return np.array([theta.max(initial=-np.inf), -theta.min(initial=np.inf), boundary.max(initial=-np.inf),
                     -boundary.min(initial=np.inf), source])


def _nothing_to_solve_answer(reduced) -> bool:
    """:func:`nothing_to_solve`'s answer from the maxima over the ranks of its five values."""
    hi, neg_lo, b_hi, neg_b_lo, source = reduced
    if source > 0.0 or not np.isfinite(hi) or hi != -neg_lo:
        return False
    return not np.isfinite(b_hi) or (b_hi == hi and -neg_b_lo == hi)
