"""Convergence measures: one per field the stagger converges (the paper's w norms, eq 47).

For a field u (positions, or a per-atom field a fix declares with ``converge``) in the iterations
K of the window from L to L+1:

    w_K = sum_i ||u_i^{L+1,K} - u_i^{L+1,K-1}|| / sum_i ||u_i^{L+1,K} - u_i^L||

with |.| of a scalar field and the Euclidean norm of each particle's row for a vector field (the
positions: the paper's w_r). 0 when nothing changed since the last iterate; inf when the iterate
changed but not against the start of the window.

Rank-local (docs/design.md decision 7): each rank holds the rows of the atoms it owned at the
window's checkpoint (:class:`WindowRows`, sorted by tag: independent of LAMMPS's local order,
which changes when LAMMPS re-neighbours), the two sums of eq 47 are per-rank sums completed by
one reduction, and an atom that changed rank during a pass is handed back to its row's rank by
an exchange of the moved atoms only. Nothing here is proportional to the global atom count.
"""
from __future__ import annotations

import math

import numpy as np


def ratio(change: float, scale: float) -> float:
    """w = change / scale (eq 47), from the two global sums.

    Parameters
    ----------
    change, scale : float
        sum_i ||u_i^K - u_i^{K-1}|| and sum_i ||u_i^K - u_i^L|| over every rank.

    Returns
    -------
    float
        0 when the change vanishes (nothing moved); inf when only the scale does.
    """
    change, scale = float(change), float(scale)
    if change == 0.0:
        return 0.0
    return change / scale if scale > 0.0 else math.inf


def relative_change(now: np.ndarray, prev: np.ndarray, start: np.ndarray) -> float:
    """w_K = sum_i ||u_i^K - u_i^{K-1}|| / sum_i ||u_i^K - u_i^L|| (eq 47) of whole arrays.

    Parameters
    ----------
    now, prev, start : ndarray
        u^{L+1,K}, u^{L+1,K-1} and u^L, row by row the same particles.

    Returns
    -------
    float
        0 when both sums vanish (nothing moved); inf when only the denominator does.
    """
    return ratio(*change_sums(now, prev, start))


def change_sums(now: np.ndarray, prev: np.ndarray, start: np.ndarray) -> tuple[float, float]:
    """The two sums of eq 47 over these rows: sum ||now - prev|| and sum ||now - start||.

    Parameters
    ----------
    now, prev, start : ndarray
        u^{L+1,K}, u^{L+1,K-1} and u^L, row by row the same particles.

    Returns
    -------
    (float, float)
    """
    return float(norms(now - prev).sum()), float(norms(now - start).sum())


def norms(u: np.ndarray) -> np.ndarray:
    """|u_i| per particle: the absolute value of a scalar field, the length of a vector's row.

    Parameters
    ----------
    u : ndarray
        (n,) or (n, d).

    Returns
    -------
    ndarray
        (n,).
    """
    return np.abs(u) if u.ndim == 1 else np.sqrt(np.einsum("ij,ij->i", u, u))


class WindowRows:
    """This rank's rows of a window's iterates: the atoms it owned at the window's checkpoint,
    in the checkpoint's order (sorted by tag), then atoms that appeared during the window and
    were in nobody's rows (fix pour, deposit), adopted by their owner.

    Parameters
    ----------
    comm : mpi4py.MPI.Comm
        The run's communicator.
    tags : ndarray of int
        The checkpoint's atom tags on this rank (sorted).
    """

    def __init__(self, comm, tags: np.ndarray):
        self.comm = comm
        self.parallel = comm.Get_size() > 1
        self.tags = np.asarray(tags, dtype=np.int64)
        self._sorted = None

    def lookup(self, tags: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row of each tag and whether it is one of this rank's rows.

        Parameters
        ----------
        tags : ndarray of int

        Returns
        -------
        row : ndarray of int
            Meaningful where ``found``.
        found : ndarray of bool
        """
        if self._sorted is None:
            order = np.argsort(self.tags, kind="stable")
            self._sorted = (order, self.tags[order])
        order, ordered = self._sorted
        if not len(ordered):
            return np.zeros(len(tags), dtype=np.int64), np.zeros(len(tags), dtype=bool)
        pos = np.minimum(np.searchsorted(ordered, tags), len(ordered) - 1)
        return order[pos], ordered[pos] == tags

    def adopt(self, tags: np.ndarray) -> None:
        """New rows at the end (atoms that appeared in this window on this rank).

        Parameters
        ----------
        tags : ndarray of int
        """
        if len(tags):
            self.tags = np.concatenate([self.tags, np.asarray(tags, dtype=np.int64)])
            self._sorted = None

    def all(self, flag: bool) -> bool:
        """Whether ``flag`` holds on every rank (collective).

        Parameters
        ----------
        flag : bool

        Returns
        -------
        bool
        """
        if not self.parallel:
            return bool(flag)
        from mpi4py import MPI

        return bool(self.comm.allreduce(bool(flag), op=MPI.LAND))

    def sums(self, values) -> np.ndarray:
        """Sums over ranks of a few scalars, in one reduction (collective).

        Parameters
        ----------
        values : array_like of float
            This rank's parts.

        Returns
        -------
        ndarray
        """
        local = np.ascontiguousarray(values, dtype=float)
        if not self.parallel:
            return local.copy()
        from mpi4py import MPI

        out = np.empty_like(local)
        self.comm.Allreduce(local, out, op=MPI.SUM)
        return out

    def align(self, tags_now: np.ndarray, adopt: bool = True, rank: np.ndarray | None = None) -> "Alignment":
        """The map between this rank's rows and the atoms it owns now (collective).

        Parameters
        ----------
        tags_now : ndarray of int
            The tags of the local atoms now, in LAMMPS's local order.
        adopt : bool
            Atoms in nobody's rows become rows of their owner (False: they are left out).
        rank : ndarray of int, optional
            Each atom's position among the sorted ``tags_now`` (coupler.engine.Engine.tag_rank):
            when the sorted tags are these rows (no atom came, went or changed rank), that
            position is the atom's row, without a search.

        Returns
        -------
        Alignment
        """
        return Alignment(self, np.asarray(tags_now, dtype=np.int64), adopt, rank)

    def realign(self, old_tags: np.ndarray, arrays: list) -> list:
        """Arrays over the rows ``old_tags`` of an earlier window, on this window's rows (rows of
        atoms absent then are zero). Collective.

        Parameters
        ----------
        old_tags : ndarray of int
            The earlier window's rows on this rank.
        arrays : list of ndarray
            Each len(old_tags) rows long.

        Returns
        -------
        list of ndarray
        """
        return self.align(old_tags, adopt=False).collect(arrays)

    def space(self, blocks: int) -> "RowSpace":
        """These rows as the vector space of ``blocks`` concatenated per-row fields (what an
        acceleration iterates on).

        Parameters
        ----------
        blocks : int
            Fields concatenated.

        Returns
        -------
        RowSpace
        """
        return RowSpace(self, blocks)


def _offered(comm, tags: np.ndarray, arrays: list) -> tuple[np.ndarray, list]:
    """Every rank's (tags, arrays) offered to all, concatenated (collective; the moved atoms
    only, so its size is the migration's, not the atom count's)."""
    parts = comm.allgather((tags, arrays)) if comm.Get_size() > 1 else [(tags, arrays)]
    all_tags = np.concatenate([t for t, _ in parts]).astype(np.int64)
    joined = [np.concatenate([a[k] for _, a in parts]) for k in range(len(arrays))]
    return all_tags, joined


def _find(offered_tags: np.ndarray, wanted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions of ``wanted`` tags among ``offered_tags`` and whether each is there."""
    if not len(offered_tags):
        return np.zeros(len(wanted), dtype=np.int64), np.zeros(len(wanted), dtype=bool)
    order = np.argsort(offered_tags, kind="stable")
    ordered = offered_tags[order]
    pos = np.minimum(np.searchsorted(ordered, wanted), len(ordered) - 1)
    return order[pos], ordered[pos] == wanted


class Alignment:
    """Rows of a window against the atoms a rank owns now (see :meth:`WindowRows.align`).

    Parameters
    ----------
    rows : WindowRows
    tags_now : ndarray of int
        The local atoms' tags now.
    adopt : bool
        Whether atoms in nobody's rows become rows of their owner.
    """

    def __init__(self, rows: WindowRows, tags_now: np.ndarray, adopt: bool, rank: np.ndarray | None = None):
        self.rows = rows
        self.tags_now = tags_now
        if rank is not None and len(tags_now) == len(rows.tags) and np.array_equal(rows.tags[rank], tags_now):
            # the rows are these atoms' tags, sorted (rank is a permutation): an atom's row is its place
            self.row = rank
            self.present = np.ones(len(rank), dtype=bool)
        else:
            self.row, self.present = rows.lookup(tags_now)
        complete = bool(self.present.all()) and len(tags_now) == len(rows.tags)
        self.moved = not rows.all(complete)
        if self.moved and adopt:
            # atoms in nobody's rows (inserted during the pass): claimed by no rank's rows
            strangers = tags_now[~self.present]
            offered, _ = _offered(rows.comm, strangers, [])
            _, claimed_here = rows.lookup(offered)
            claimed = claimed_here.astype(np.uint8)
            if rows.parallel:
                from mpi4py import MPI

                rows.comm.Allreduce(MPI.IN_PLACE, claimed, op=MPI.LOR)
            rows.adopt(strangers[np.isin(strangers, offered[claimed == 0])])
            self.row, self.present = rows.lookup(tags_now)

    def collect(self, arrays: list) -> list:
        """Per-local-atom arrays (LAMMPS's order now) as arrays over the rows (collective when
        atoms moved: the moved ones are exchanged). Rows of atoms no rank holds are zero.

        Parameters
        ----------
        arrays : list of ndarray
            nlocal rows each.

        Returns
        -------
        list of ndarray
            len(rows.tags) rows each, new copies.
        """
        n = len(self.rows.tags)
        out = []
        for values in arrays:
            values = np.asarray(values)
            got = np.zeros((n,) + values.shape[1:], dtype=float)
            got[self.row[self.present]] = values[self.present]
            out.append(got)
        if self.moved:
            away = ~self.present
            offered, joined = _offered(self.rows.comm, self.tags_now[away],
                                       [np.asarray(v)[away] for v in arrays])
            missing = np.ones(n, dtype=bool)
            missing[self.row[self.present]] = False
            where, found = _find(offered, self.rows.tags[missing])
            targets = np.flatnonzero(missing)[found]
            for got, values in zip(out, joined):
                got[targets] = values[where[found]]
        return out

    def scatter(self, arrays: list) -> list:
        """Arrays over the rows as per-local-atom arrays in LAMMPS's order now (collective when
        atoms moved). Local atoms in no rank's rows get zero.

        Parameters
        ----------
        arrays : list of ndarray
            len(rows.tags) rows each.

        Returns
        -------
        list of ndarray
            nlocal rows each.
        """
        out = []
        for values in arrays:
            values = np.asarray(values)
            got = np.zeros((len(self.tags_now),) + values.shape[1:], dtype=float)
            got[self.present] = values[self.row[self.present]]
            out.append(got)
        if self.moved:
            held = np.zeros(len(self.rows.tags), dtype=bool)
            held[self.row[self.present]] = True
            offered, joined = _offered(self.rows.comm, self.rows.tags[~held], [np.asarray(v)[~held] for v in arrays])
            away = np.flatnonzero(~self.present)
            where, found = _find(offered, self.tags_now[away])
            for got, values in zip(out, joined):
                got[away[found]] = values[where[found]]
        return out


class RowSpace:
    """The vector space an acceleration iterates on: ``blocks`` per-row fields of a window's
    rows, concatenated; its dot products are reductions (coupler/coupling/acceleration.py).

    Parameters
    ----------
    rows : WindowRows
    blocks : int
        Fields concatenated.
    """

    def __init__(self, rows: WindowRows, blocks: int):
        self.rows = rows
        self.blocks = blocks
        self.tags = rows.tags.copy()

    def sums(self, values) -> np.ndarray:
        """Sums over ranks of a few scalars (collective). See :meth:`WindowRows.sums`.

        Parameters
        ----------
        values : array_like of float

        Returns
        -------
        ndarray
        """
        return self.rows.sums(values)

    def all(self, flag: bool) -> bool:
        """Whether ``flag`` holds on every rank (collective).

        Parameters
        ----------
        flag : bool

        Returns
        -------
        bool
        """
        return self.rows.all(flag)

    def realign(self, old_tags: np.ndarray, vectors: list) -> list:
        """Vectors of this space over an earlier window's rows, on this window's rows (collective).

        Parameters
        ----------
        old_tags : ndarray of int
            The earlier window's rows on this rank.
        vectors : list of ndarray
            blocks * len(old_tags) each.

        Returns
        -------
        list of ndarray
        """
        n = len(old_tags)
        split = [v.reshape(self.blocks, n).T for v in vectors]    # rows x blocks
        return [v.T.reshape(-1) for v in self.rows.realign(old_tags, split)]


class FieldMeasure:
    """The w norm of one field over one window, on this rank's rows (:class:`WindowRows`).

    Parameters
    ----------
    name : str
        ``r`` for positions, else the ``Converged.name`` of the fix (``theta``): the error
        column ``err_NAME`` and the tolerance ``tol_NAME``.
    field : str or None
        The per-atom field ``d_FIELD`` (None: positions).
    tol : float
        TOL of this field (dimensionless).
    start : ndarray
        u^L over this rank's rows.
    """

    def __init__(self, name: str, field: str | None, tol: float, start: np.ndarray):
        self.name = name
        self.field = field
        self.tol = tol
        self.start = start
        self.prev = start
        self.first: float | None = None   # w at the first iteration (the paper's w_0 of eq 49)

    def sums(self, now: np.ndarray) -> tuple[float, float]:
        """This rank's parts of the two sums of eq 47 for the iterate ``now``.

        Parameters
        ----------
        now : ndarray
            u^{L+1,K} over this rank's rows.

        Returns
        -------
        (float, float)
            sum ||now - prev||, sum ||now - start|| over this rank's rows.

        Notes
        -----
        Atoms inserted during this window's pass (fix pour or deposit when the pass is not
        repeated) are rows after the earlier ones; they have no earlier iterate and start as
        ``now``: their own motion in the window counts neither in the change nor in the scale.
        """
        if len(now) > len(self.prev):
            appeared = now[len(self.prev):]
            self.prev = np.concatenate([self.prev, appeared])
            self.start = np.concatenate([self.start, appeared])
        return change_sums(now, self.prev, self.start)

    def advance(self, now: np.ndarray) -> None:
        """``now`` becomes the previous iterate of the next iteration.

        Parameters
        ----------
        now : ndarray
            u^{L+1,K} over this rank's rows.
        """
        self.prev = now
