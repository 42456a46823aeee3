"""Linear algebra on rank-local rows: the distributed solves of the current and the heat.

Each MPI rank owns the rows of its own atoms (docs/design.md decision 7). A graph ``g`` here is
a rank-local graph (coupler.graph.LocalGraph): atom slots 0..nlocal-1 are the rank's own atoms,
the slots after them ghost copies; contacts ``g.i`` (own) - ``g.j`` (own or ghost) each appear
on exactly one rank. ``g.spread`` fills ghost slots from their owners and ``g.fold`` adds ghost
slots' contributions into their owners (LAMMPS's forward and reverse communication, the pattern
of fix qeq/reaxff's distributed CG); ``g.allsum`` / ``g.allmax`` are reductions. Every function
is collective: every rank calls it with its own part, in the same order.

- :func:`cluster_max`: the maximum of per-atom indicators over each contact cluster (which
  clusters reach an electrode, or two), by local connected components and a few exchanges.
- :class:`RowLaplacian`: the product with ``diag(extra) + L`` restricted to a set of free atoms,
  L the weighted graph Laplacian of the contacts ((L x)_i = sum_j w_ij (x_i - x_j)); one ghost
  exchange each way per product.
- :class:`BlockPreconditioner`: block Jacobi over ranks with an incomplete LU factorisation
  (scipy.sparse.linalg.spilu) of each rank's own block; kept while the contact pattern is
  unchanged and it still pays (values drift slowly between iterations and windows).
- :func:`pcg`: flexible (Polak-Ribiere) preconditioned conjugate gradients, warm-started; two
  reductions per iteration; with a compiled preconditioner (``PRECONDITIONERS``: Jacobi, IC(0),
  MIC(0), D-ILU and modified D-ILU of each rank's block) the whole iteration runs in the plugin.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coupler.arrays import lazy_module

from fixes.linalg import PatternCache, reduced_laplacian
from fixes.plugin import PRECONDITIONERS

sp = lazy_module("scipy.sparse")   # the numpy/scipy fallbacks only: imported on first use
spla = lazy_module("scipy.sparse.linalg")
csgraph = lazy_module("scipy.sparse.csgraph")


__all__ = ["cluster_max", "RowLaplacian", "BlockPreconditioner", "PCGResult", "pcg", "row_sum", "MIC_RELAXATION",
           "PRECONDITIONERS", "DEFAULT_PRECONDITIONER"]

# the current's default (sinter/electric ``preconditioner``): the fastest cold solve of eq 42 at
# the benches' tolerance 1e-10 at 1e3, 1e4 and 1e5 spheres (coupler/bench/current.py
# ``distributed``, thread CPU time on a loaded machine: 1e4 9.0 ms vs Jacobi 11.3 ms, 1e5 185 vs
# 505 ms; iterations 23/30/51 vs 34/66/142)
DEFAULT_PRECONDITIONER = "mdic"

# MIC(0)'s and MDIC's relaxation: the share of the dropped fill moved onto the diagonal (1: the
# row sums of the factor equal the matrix's; a little less keeps the pivots away from zero on the
# interior of a near-Neumann block). Chosen by the iteration counts of coupler/bench/current.py.
MIC_RELAXATION = 0.95


def row_sum(g, values_i, values_j=None) -> np.ndarray:
    """Per own atom, the sum over its contacts of a per-contact value: ``values_i`` counted at
    the contact's end i, ``values_j`` (default: the same values) at its end j (collective).

    Parameters
    ----------
    g : LocalGraph
    values_i : ndarray, shape (m,)
    values_j : ndarray, shape (m,), optional

    Returns
    -------
    ndarray, shape (nlocal,)
    """
    values_j = values_i if values_j is None else values_j
    return g.fold(g.contact_sum(values_i, values_j))


def _per_atom_columns(values, nlocal: int) -> np.ndarray:
    """``values`` as a float copy of shape (nlocal, k); a rank without atoms keeps its k columns
    (reshape(0, -1) cannot infer them, and every rank must exchange the same k)."""
    values = np.array(values, dtype=float)
    if values.ndim == 2 and values.shape[0] == nlocal:
        return values
    return values.reshape(nlocal, -1) if nlocal else values.reshape(0, 1)


def cluster_max(g, connected_edge, values, memo: dict | None = None) -> np.ndarray:
    """For every own atom, the maximum of ``values`` over its contact cluster (edges where
    ``connected_edge``), over all ranks (collective).

    Local clusters are the connected components over all slots (a ghost slot links the own atoms
    touching it); their maxima cross rank boundaries through ghost slots, forward and back,
    until no rank sees a change: a few exchanges (about the number of rank boundaries a cluster
    spans). With the plugin loaded the whole search runs in its C++ (fixes/plugin/sinter_cluster.h),
    otherwise in numpy/scipy (:func:`_cluster_max_numpy`, the same passes). With ``memo`` (a dict
    the caller keeps), the last answer is reused when no rank's contacts, slots or values changed
    (one reduction to agree on it); a graph whose topology the exchange numbers
    (coupler.field_comm.FieldComm.topology_of) is compared by that number, the connected contacts
    and the values, with no pass over its pairs.

    Parameters
    ----------
    g : LocalGraph
    connected_edge : ndarray of bool, shape (m,)
    values : ndarray, shape (nlocal, k)
        Non-negative indicators (e.g. "touches electrode k").
    memo : dict, optional
        The caller's memory of the last call.

    Returns
    -------
    ndarray, shape (nlocal, k)
    """
    values = _per_atom_columns(values, g.nlocal)
    if memo is not None:
        connected_edge = np.asarray(connected_edge, dtype=bool)
        exchange = getattr(g, "exchange", None)
        topology = exchange.topology_of(g.i) if hasattr(exchange, "topology_of") else None
        if topology is not None:   # slots and pairs as in every graph of this number
            key = (np.array([topology, g.nlocal, g.n]), connected_edge, values)
        else:
            edges = np.flatnonzero(connected_edge)
            key = (g.tag, g.i[edges], g.j[edges], values)
        same = "key" in memo and all(a.shape == b.shape and np.array_equal(a, b) for a, b in zip(key, memo["key"]))
        if g.allmax(float(not same)) == 0.0:
            return memo["result"].copy()
    exchange = getattr(g, "exchange", None)
    if hasattr(exchange, "cluster_max"):
        result, passes = exchange.cluster_max(g.i, g.j, connected_edge, g.n, values)
        exchange.reductions += passes     # one max-reduction of one value per pass, as allmax counts
        exchange.reduced_values += passes
    else:
        result = _cluster_max_numpy(g, connected_edge, values)
    if memo is not None:
        memo["key"], memo["result"] = tuple(np.array(a) for a in key), result.copy()
    return result


def _cluster_max_numpy(g, connected_edge, values) -> np.ndarray:
    """:func:`cluster_max` without its memo in numpy/scipy (the compiled search's reference)."""
    values = _per_atom_columns(values, g.nlocal)
    if hasattr(g, "components"):   # the plugin's union-find
        count, label = g.components(connected_edge)
    else:
        edges = np.flatnonzero(connected_edge)
        adjacency = sp.coo_array((np.ones(len(edges)), (g.i[edges], g.j[edges])), shape=(g.n, g.n))
        count, label = csgraph.connected_components(adjacency, directed=False)
    result = values.copy()
    while True:
        before = result.copy()
        for k in range(result.shape[1]):
            slots = g.spread(result[:, k])
            best = np.zeros(count)
            np.maximum.at(best, label, slots)
            result[:, k] = g.fold_max(best[label])
        changed = float(np.any(result != before))
        if g.allmax(changed) == 0.0:
            break
    return result


class RowLaplacian:
    """The product y = (diag(extra) + L)_FF x on own rows, F the free atoms (collective).

    L is the weighted graph Laplacian of the contacts, (L x)_i = sum_j w_ij (x_i - x_j), with
    the degree of a free row summing all its contacts (to free and to fixed atoms alike, as a
    reduced Laplacian does). Vectors are per own atom (nlocal); rows and columns outside F are
    zero in and out. Matrix-free: x (zero outside F) is spread to the ghost slots, each rank
    applies the Laplacian of its own contacts in one compiled pass over them (g.laplacian), and
    ghost rows' partial sums are folded into their owners; with x zero outside F that is
    exactly L_FF x_F on the free rows. Nothing is assembled; the CSR of the own block is built
    only when a block preconditioner asks for it.

    Parameters
    ----------
    g : LocalGraph
    w : ndarray, shape (m,)
        Contact weights.
    free : ndarray of bool, shape (nlocal,)
        The unknowns.
    extra : ndarray, shape (nlocal,), optional
        Added to the diagonal (capacities, electrode or wall conductances).
    patterns : fixes.linalg.PatternCache, optional
        Where the own block's CSR pattern is kept between calls.
    degree : ndarray, shape (nlocal,), optional
        ``row_sum(g, w)`` when the caller has it already (e.g. from a fused compiled pass).
    """

    def __init__(self, g, w, free, extra=None, patterns: PatternCache | None = None, degree=None):
        self.g = g
        self.w = np.ascontiguousarray(w, dtype=float)
        self.free = np.asarray(free, dtype=bool)
        self.extra = np.zeros(g.nlocal) if extra is None else np.asarray(extra, dtype=float)
        self.patterns = patterns
        # the full diagonal of the own rows: the degrees summed over every rank's contacts
        self.diagonal = (row_sum(g, self.w) if degree is None else degree) + self.extra
        self.own_free = np.flatnonzero(self.free)
        self.products = 0

    def __call__(self, x: np.ndarray) -> np.ndarray:
        g = self.g
        x = np.where(self.free, x, 0.0)
        y = g.fold(g.laplacian(self.w, g.spread(x))).copy()
        y += self.extra * x
        y[~self.free] = 0.0
        self.products += 1
        return y

    def own_block(self) -> sp.csr_array:
        """The own free rows and columns with the full diagonal: this rank's diagonal block.

        Returns
        -------
        scipy.sparse.csr_array
            k x k, k = own free atoms, in their order.
        """
        g = self.g
        own = np.flatnonzero(g.j < g.nlocal)   # contacts with both ends own
        block = reduced_laplacian(g.nlocal, g.i[own], g.j[own], self.w[own], self.own_free,
                                  patterns=self.patterns)
        block.setdiag(self.diagonal[self.own_free])
        return block


class BlockPreconditioner:
    """Block Jacobi over ranks, an incomplete LU (spilu) of each rank's own block.

    A factorisation is reused while the block's sparsity pattern stays the same (the contacts
    and the free atoms) and the iteration count stays within ``slack`` times the count right
    after the last factorisation; the values drift little between the iterations of a window,
    and flexible CG tolerates a preconditioner that is not exactly the matrix's.

    Parameters
    ----------
    drop_tol : float
        spilu's drop tolerance (dimensionless, relative).
    fill_factor : float
        spilu's fill bound.
    slack : float
        Refactor when iterations exceed slack x the fresh count (and 8).
    """

    def __init__(self, drop_tol: float = 1e-5, fill_factor: float = 30.0, slack: float = 2.0):
        self.drop_tol, self.fill_factor, self.slack = drop_tol, fill_factor, slack
        self.factor = None
        self.key = None
        self.fresh_iterations = None
        self.stale = False
        self.factorisations = 0

    def prepare(self, op: RowLaplacian) -> None:
        """Factor the operator's own block unless the kept factor still serves.

        Parameters
        ----------
        op : RowLaplacian
        """
        block = op.own_block()
        key = (block.shape, block.nnz, hash(block.indices.tobytes()), hash(block.indptr.tobytes()))
        if self.factor is not None and key == self.key and not self.stale:
            self.reused = True
            return
        self.reused = False
        self.key, self.stale, self.fresh_iterations = key, False, None
        self.own_free = op.own_free
        if block.shape[0] == 0:
            self.factor = None
            return
        self.factor = spla.spilu(sp.csc_array(block), drop_tol=self.drop_tol, fill_factor=self.fill_factor)
        self.factorisations += 1

    def __call__(self, r: np.ndarray, op: RowLaplacian) -> np.ndarray:
        z = np.zeros_like(r)
        if self.factor is not None:
            z[op.own_free] = self.factor.solve(r[op.own_free])
        return z

    def record(self, iterations: int) -> None:
        """Judge whether the kept factor still pays after a solve of ``iterations``.

        Parameters
        ----------
        iterations : int
        """
        if self.fresh_iterations is None:
            self.fresh_iterations = iterations
        elif iterations > max(8, self.slack * self.fresh_iterations):
            self.stale = True


@dataclass(frozen=True)
class PCGResult:
    """A distributed solve's outcome.

    Parameters
    ----------
    x : ndarray, shape (nlocal,)
        The solution on own rows.
    iterations : int
        CG iterations.
    residual : float
        ||b - A x||_2 / ||b||_2 over all ranks (recomputed from x, dimensionless).
    """

    x: np.ndarray
    iterations: int
    residual: float


def pcg(op: RowLaplacian, b, x0=None, preconditioner: BlockPreconditioner | str | None = None,
        rtol: float = 1e-12, maxiter: int | None = None) -> PCGResult:
    """Solve op x = b on the free own rows by flexible preconditioned CG (collective).

    beta = r_{k+1}.(z_{k+1} - z_k) / r_k.z_k (Polak-Ribiere), which stays a descent method when
    the preconditioner is slightly unsymmetric (an incomplete LU) or kept from an earlier
    matrix. Per iteration: one product (a ghost exchange each way), one preconditioner
    application (local), two reductions (p.Ap, then r.z, r.z_old and r.r together). With a
    compiled preconditioner named by a string (or None: Jacobi) the graph's compiled CG runs
    instead (the plugin's sinter_pcg: the same iteration with beta = r.z / r_old.z_old, exact for
    its symmetric preconditioners; two reductions of one and two doubles per iteration).

    Parameters
    ----------
    op : RowLaplacian
        The operator (SPD on the free rows).
    b : ndarray, shape (nlocal,)
        Right-hand side (zero outside the free rows).
    x0 : ndarray, shape (nlocal,), optional
        Warm start.
    preconditioner : BlockPreconditioner or {"jacobi", "ic0", "mic0", "dic", "mdic"}, optional
        None: Jacobi (the operator's diagonal). A name: block Jacobi over ranks with, on each
        rank's own block, its diagonal, its incomplete Cholesky factor IC(0), the modified one
        MIC(0) relaxed by MIC_RELAXATION, or the diagonal-only D-ILU, plain or modified as
        MIC(0) (DIC, MDIC: CG in Eisenstat's form, an iteration for the cost of a Jacobi one;
        fixes/plugin/sinter_precond.h), built in the plugin: its sparsity pattern (and DIC's and
        MDIC's row order) kept while the contacts and free rows stay the same, its values and
        pivots from this matrix at every solve (never a lagged factor).
    rtol : float
        Target ||b - A x|| / ||b|| over all ranks.
    maxiter : int, optional
        Iteration cap (default: 10 x the free atoms of the largest rank, at least 100).

    Returns
    -------
    PCGResult

    Raises
    ------
    RuntimeError
        The target is not reached within maxiter (a matrix that is not SPD, or an absurd rtol).
    """
    g = op.g
    free = op.free
    b = np.where(free, np.asarray(b, dtype=float), 0.0)
    x = np.zeros(g.nlocal) if x0 is None else np.where(free, np.asarray(x0, dtype=float), 0.0)
    compiled = preconditioner is None or isinstance(preconditioner, str)
    name = "jacobi" if preconditioner is None else preconditioner
    if maxiter is None:
        maxiter = max(100, 10 * int(g.allmax(float(np.count_nonzero(free)))))
    if compiled and hasattr(g, "compiled_pcg"):   # the same iteration, in the plugin
        x, status, iterations, residual = g.compiled_pcg(op.w, free, op.extra, op.diagonal, b, x, rtol, maxiter,
                                                         name, MIC_RELAXATION)
        if status == 2:
            raise RuntimeError("distributed CG broke down (p.Ap <= 0); is the matrix SPD?")
        if status == 1:
            raise RuntimeError(f"distributed CG did not reach rtol={rtol:g} in {maxiter} iterations "
                               f"(residual {residual:.3g})")
        return PCGResult(x, iterations, residual)
    if name != "jacobi" and compiled:
        raise ValueError(f"preconditioner {name} needs the plugin's compiled CG (a LocalGraph with compiled_pcg)")
    if compiled:
        inverse_diagonal = np.divide(1.0, op.diagonal, out=np.zeros(g.nlocal), where=free & (op.diagonal > 0))

        def apply(r):
            return r * inverse_diagonal
    else:
        preconditioner.prepare(op)

        def apply(r):
            return preconditioner(r, op)
    r = b - op(x)
    z = apply(r)
    rz, bb, rr = g.allsum([_dot(r, z), _dot(b, b), _dot(r, r)])
    if bb == 0.0:
        return PCGResult(np.zeros(g.nlocal), 0, 0.0)
    target = rtol * rtol * bb
    p = z.copy()
    iterations = 0
    while rr > target:
        if iterations >= maxiter:
            raise RuntimeError(f"distributed CG did not reach rtol={rtol:g} in {maxiter} iterations "
                               f"(residual {np.sqrt(rr / bb):.3g})")
        ap = op(p)
        (pap,) = g.allsum([_dot(p, ap)])
        if not pap > 0.0:
            raise RuntimeError(f"distributed CG broke down (p.Ap = {pap:.3g}); is the matrix SPD?")
        alpha = rz / pap
        x += alpha * p
        r -= alpha * ap
        z_old = z
        z = apply(r)
        rz_new, rz_cross, rr = g.allsum([_dot(r, z), _dot(r, z_old), _dot(r, r)])
        beta = (rz_new - rz_cross) / rz
        rz = rz_new
        p = z + beta * p
        iterations += 1
    if preconditioner is not None:
        preconditioner.record(iterations)
    final = b - op(x)
    (fr,) = g.allsum([_dot(final, final)])
    return PCGResult(x, iterations, float(np.sqrt(fr / bb)))


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    """a.b by numpy's pairwise sum, not BLAS: a threaded BLAS dot spins on a loaded machine,
    and the result does not depend on the BLAS thread count."""
    return float(np.multiply(a, b).sum())
