"""The contact graph the field solves work on: rank-local, with a global view on request.

LAMMPS decomposes the particles over MPI ranks; each rank holds its own atoms and ghost copies of
its neighbours' atoms. :class:`LocalGraph` is what a rank assembles its rows from (docs/design.md
decision 7): per atom (own atoms first, then ghost slots) tag, position, radius, mass and type as
LAMMPS holds them, and this rank's touching pairs (i own, j own or ghost; each pair on one rank
only) found by the plugin in one compiled pass over the pair style's neighbour list. Ghost values of
a field come from LAMMPS's own communication (the plugin's fix SINTER/COMM): ``spread`` (owners ->
ghosts, before a product) and ``fold`` (ghost contributions -> owners, after it); dot products are
``allsum`` reductions. Nothing here is proportional to the global atom count.

:class:`ContactGraph` is what build_graph returns: the local graph as ``.local`` plus, built on
first use, the global view every rank shares (per-particle arrays in rank-major order of own atoms,
each rank's own atoms the slice ``own``) for the consumers that still want the whole graph (bonds
and necks at accepted states, the serial reference solvers, the stagger's tag-indexed iterates). A
fields-only solve never builds it.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from coupler.arrays import gather as _gather


@dataclass
class WallContacts:
    """Particles touching one wall: particle index and overlap delta = R - gap (m).

    Parameters
    ----------
    index : ndarray of int
        Particle indices (into the owning graph's arrays: own atoms of a LocalGraph, global
        indices of a ContactGraph).
    overlap : ndarray of float
        delta = R_i - gap (m), > 0 (eq 13-17).
    """

    index: np.ndarray
    overlap: np.ndarray


@dataclass
class LocalGraph:
    """This rank's rows: own atoms 0..nlocal-1, ghost slots after them, and its touching pairs.

    Parameters
    ----------
    nlocal : int
        Own atoms.
    tag, x, radius, mass, type : ndarray
        Per atom slot (own, then ghosts): atom ID, position (m), R (m), m (kg), LAMMPS type.
    i, j : ndarray of int
        Touching pairs: i own, j own or a ghost slot; each pair on exactly one rank.
    distance : ndarray of float
        |r_i - r_j| (m).
    walls : dict of str to WallContacts
        Wall fix ID -> the own atoms touching it.
    comm : mpi4py.MPI.Comm
        The run's communicator.
    exchange : coupler.field_comm.FieldComm
        The ghost exchange.
    """

    nlocal: int
    tag: np.ndarray
    x: np.ndarray
    radius: np.ndarray
    mass: np.ndarray
    type: np.ndarray
    i: np.ndarray
    j: np.ndarray
    distance: np.ndarray
    walls: dict
    comm: object
    exchange: object
    _pair_geometry: tuple | None = field(default=None, repr=False, compare=False)
    last_pcg: dict | None = field(default=None, repr=False, compare=False)
    halo_generation: int | None = None   # its contacts' direct halo (FieldComm.exchange_mode; None: other pairs)

    @property
    def n(self) -> int:
        """Atom slots (own + ghost)."""
        return len(self.tag)

    @property
    def own(self) -> slice:
        return slice(0, self.nlocal)

    @property
    def ncontacts(self) -> int:
        return len(self.i)

    @property
    def volume(self) -> np.ndarray:
        """Particle volumes 4/3 pi R^3 (m^3) per slot."""
        return (4.0 / 3.0) * np.pi * self.radius**3

    def pair_geometry(self) -> tuple[np.ndarray, np.ndarray]:
        """Contact radius a_ij (m) and area A_ij (m^2) of this rank's contacts (eq 7-12), once
        per graph (the current and the heat both need them).

        Returns
        -------
        a, area : ndarray
        """
        if self._pair_geometry is None:
            from fixes.geometry import pair_contact_area

            self._pair_geometry = pair_contact_area(self.radius[self.i], self.radius[self.j], self.distance)
        return self._pair_geometry

    def laplacian(self, w, slot_values) -> np.ndarray:
        """Per slot, sum over this rank's contacts at it of w (x_slot - x_other): the local part
        of (L x), compiled (the plugin); :meth:`fold` completes the own rows.

        Parameters
        ----------
        w : ndarray, shape (m,)
            Contact weights.
        slot_values : ndarray, shape (n,)
            x per slot (ghosts filled, e.g. by :meth:`spread`).

        Returns
        -------
        ndarray, shape (n,)
        """
        return self.exchange.laplacian_apply(self.i, self.j, np.asarray(w, dtype=float),
                                             np.ascontiguousarray(slot_values, dtype=float))

    def contact_sum(self, values_i, values_j) -> np.ndarray:
        """Per slot, the sum of ``values_i`` over contacts whose end i it is and of ``values_j``
        over those whose end j it is, compiled; :meth:`fold` completes the own rows.

        Parameters
        ----------
        values_i, values_j : ndarray, shape (m,)

        Returns
        -------
        ndarray, shape (n,)
        """
        return self.exchange.contact_sum(self.i, self.j, np.ascontiguousarray(values_i, dtype=float),
                                         np.ascontiguousarray(values_j, dtype=float), self.n)

    def components(self, connected) -> tuple[int, np.ndarray]:
        """This rank's contact clusters over its slots (compiled union-find; no communication).

        Parameters
        ----------
        connected : ndarray of bool, shape (m,)
            Which contacts join their ends.

        Returns
        -------
        (int, ndarray)
            The count and each slot's cluster label.
        """
        return self.exchange.components(self.i, self.j, connected, self.n)

    def compiled_pcg(self, w, free, extra, diagonal, b, x0, rtol: float, maxiter: int,
                     preconditioner: str = "jacobi", omega: float = 1.0, **options):
        """Preconditioned CG of (diag(extra) + L)_FF x = b on own rows in the plugin's C++
        (collective): coupler.field_comm.FieldComm.pcg, whose parameters these are. Its reductions
        are counted with this graph's; the last call's statistics are kept in ``last_pcg``.

        Parameters
        ----------
        w, free, extra, diagonal, b, x0, rtol, maxiter, preconditioner, omega, **options
            As coupler.field_comm.FieldComm.pcg (options: its true_residual).

        Returns
        -------
        x : ndarray
        status : int
        iterations : int
        residual : float
        """
        ex = self.exchange
        x, status, stats, residual = ex.pcg(self.i, self.j, w, self.n, free, extra, diagonal, b, x0, rtol, maxiter,
                                            preconditioner, omega, mode=ex.exchange_mode(self), **options)
        ex.reductions, ex.reduced_values = ex.reductions + stats["reductions"], ex.reduced_values + stats["reduced"]
        self.last_pcg = stats
        return x, status, stats["iterations"], residual

    def spread(self, own_values) -> np.ndarray:
        """Own atoms' values extended to every slot: ghost slots get their owners' values by
        LAMMPS's forward communication (collective).

        Parameters
        ----------
        own_values : array_like, shape (nlocal,)

        Returns
        -------
        ndarray, shape (n,)
        """
        out = np.empty(self.n)
        out[: self.nlocal] = own_values
        self.exchange.forward(out)
        return out

    def fold(self, slot_values: np.ndarray) -> np.ndarray:
        """Per-slot contributions summed into the own atoms: each ghost slot's value is added to
        its owner's row by LAMMPS's reverse communication (collective). Overwrites the input.

        Parameters
        ----------
        slot_values : ndarray, shape (n,)

        Returns
        -------
        ndarray, shape (nlocal,)
            A view of the input's own part.
        """
        slot_values = np.ascontiguousarray(slot_values, dtype=float)
        self.exchange.reverse(slot_values)
        return slot_values[: self.nlocal]

    def fold_max(self, slot_values: np.ndarray) -> np.ndarray:
        """As :meth:`fold` with the maximum instead of the sum (collective).

        Parameters
        ----------
        slot_values : ndarray, shape (n,)

        Returns
        -------
        ndarray, shape (nlocal,)
        """
        slot_values = np.ascontiguousarray(slot_values, dtype=float)
        self.exchange.reverse(slot_values, take_max=True)
        return slot_values[: self.nlocal]

    def allsum(self, values) -> np.ndarray:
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
        self.exchange.reductions += 1
        self.exchange.reduced_values += local.size
        if self.comm.Get_size() == 1:
            return local.copy()
        from mpi4py import MPI

        out = np.empty_like(local)
        self.comm.Allreduce(local, out, op=MPI.SUM)
        return out

    def gather(self, own_values) -> np.ndarray:
        """Own atoms' values of every rank, concatenated in rank order (collective; O(N) per
        rank: for accepted states, not for the iterations' solves).

        Parameters
        ----------
        own_values : ndarray, shape (nlocal, ...)

        Returns
        -------
        ndarray
        """
        return _gather(self.comm, np.asarray(own_values))

    def allmax(self, values):
        """Maxima over ranks of a scalar or a few scalars, in one reduction (collective).

        Parameters
        ----------
        values : float or array_like of float

        Returns
        -------
        float or ndarray
            Of the input's shape.
        """
        local = np.array(values, dtype=float)   # 0-d for a scalar (ascontiguousarray makes it 1-d)
        self.exchange.reductions += 1
        self.exchange.reduced_values += local.size
        if self.comm.Get_size() == 1:
            out = local.copy()
        else:
            from mpi4py import MPI

            out = np.empty_like(local)
            self.comm.Allreduce(local, out, op=MPI.MAX)
        return float(out) if out.ndim == 0 else out


class ContactGraph:
    """The local graph (``.local``) and, built on first use, the global view every rank shares.

    Global view, per particle in rank-major order of own atoms: ``tag``, ``x`` (m), ``radius``
    (m), ``mass`` (kg), ``type``; per contact (each pair once): ``i``, ``j`` (global indices),
    ``distance`` (m); ``walls[ID]`` (global indices); ``own`` this rank's slice. Building it
    gathers every rank's atoms and contacts (O(N) per rank): the field solves do not use it.

    Parameters
    ----------
    local : LocalGraph
        This rank's part.
    """

    def __init__(self, local: LocalGraph):
        self.local = local
        self.comm = local.comm
        self._pair_geometry = None

    @cached_property
    def _view(self) -> dict:
        """The gathered per-particle arrays (the stagger's iterates need only these)."""
        loc, comm = self.local, self.comm
        nl = loc.nlocal
        counts = comm.allgather(nl) if comm.Get_size() > 1 else [nl]
        offset = int(sum(counts[: comm.Get_rank()]))
        return {"tag": _gather(comm, loc.tag[:nl]), "x": _gather(comm, loc.x[:nl]),
                "radius": _gather(comm, loc.radius[:nl]), "mass": _gather(comm, loc.mass[:nl]),
                "type": _gather(comm, loc.type[:nl]), "own": slice(offset, offset + nl), "offset": offset}

    @cached_property
    def _contact_view(self) -> dict:
        """The gathered contacts, as global indices, and the wall contacts."""
        loc, comm = self.local, self.comm
        tag = self.tag
        lookup = np.full(int(tag.max()) + 1 if len(tag) else 1, -1, dtype=np.int64)
        lookup[tag] = np.arange(len(tag))
        offset = self._view["offset"]
        return {"i": lookup[_gather(comm, loc.tag[loc.i])], "j": lookup[_gather(comm, loc.tag[loc.j])],
                "distance": _gather(comm, loc.distance),
                "walls": {w: WallContacts(_gather(comm, c.index + offset), _gather(comm, c.overlap))
                          for w, c in loc.walls.items()}}

    tag = property(lambda self: self._view["tag"])
    x = property(lambda self: self._view["x"])
    radius = property(lambda self: self._view["radius"])
    mass = property(lambda self: self._view["mass"])
    type = property(lambda self: self._view["type"])
    own = property(lambda self: self._view["own"])
    i = property(lambda self: self._contact_view["i"])
    j = property(lambda self: self._contact_view["j"])
    distance = property(lambda self: self._contact_view["distance"])
    walls = property(lambda self: self._contact_view["walls"])

    def pair_geometry(self) -> tuple[np.ndarray, np.ndarray]:
        """Contact radius a_ij (m) and area A_ij (m^2) of every contact of the global view
        (eq 7-12), once per graph.

        Returns
        -------
        a, area : ndarray
        """
        if self._pair_geometry is None:
            from fixes.geometry import pair_contact_area

            self._pair_geometry = pair_contact_area(self.radius[self.i], self.radius[self.j], self.distance)
        return self._pair_geometry

    def by_tag(self, values: np.ndarray) -> np.ndarray:
        """A global per-particle array (global-view order) re-indexed by atom tag.

        Parameters
        ----------
        values : ndarray
            Per particle, global-view order.

        Returns
        -------
        ndarray
            Indexed by atom tag (rows of absent tags are zero).
        """
        out = np.zeros((int(self.tag.max()) + 1 if self.n else 1,) + values.shape[1:])
        out[self.tag] = values
        return out

    def collect(self, local_values: np.ndarray) -> np.ndarray:
        """A per-atom array of this rank's own atoms, as a global array (global-view order).

        Parameters
        ----------
        local_values : ndarray
            Per own atom of this rank.

        Returns
        -------
        ndarray
            Per particle (collective).
        """
        return _gather(self.comm, local_values)

    @property
    def n(self) -> int:
        return len(self.tag)

    @cached_property
    def ncontacts(self) -> int:
        """Touching pairs over all ranks (a reduction, not the global view).

        Returns
        -------
        int
        """
        count = self.local.ncontacts
        return int(self.comm.allreduce(count)) if self.comm.Get_size() > 1 else count

    @property
    def volume(self) -> np.ndarray:
        """Particle volumes 4/3 pi R^3 (m^3)."""
        return (4.0 / 3.0) * np.pi * self.radius**3


def _exchange(engine):
    """The engine's ghost exchange; at the first call the plugin is built (if its sources
    changed) and loaded into LAMMPS unless the script's styles loaded it already."""
    def library():
        from fixes import plugin

        path = plugin.ensure_built(engine.comm)
        if not engine.style_present("fix", "SINTER/COMM"):
            engine.command(plugin.load_command(path))
        return path

    return engine.field_comm(library)


def build_graph(engine, wall_ids=(), timings: dict | None = None) -> ContactGraph:
    """This rank's local graph from LAMMPS's own and ghost atoms, its contacts and wall contacts.

    ``timings`` (optional) accumulates seconds under "contacts" (finding the touching pairs,
    reading the wall arrays) and "assembly" (the per-atom copies).

    Parameters
    ----------
    engine : Engine
        The LAMMPS gate.
    wall_ids : sequence of str
        Wall fixes (with ``contacts``) whose touching particles are wanted.
    timings : dict, optional
        Accumulates seconds (see above).

    Returns
    -------
    ContactGraph
        Its ``.local`` is built; the global view is built on first use.
    """
    t_start = time.perf_counter()
    exchange = _exchange(engine)
    nlocal = engine.nlocal
    found, halo_generation = exchange.contacts(), exchange.halo_generation   # (FieldComm.exchange_mode)
    if found is None:   # a pair style without its own neighbour list: LAMMPS's computes, by tag
        found, halo_generation = _contacts_from_computes(engine), None
    i, j, dist = found[:3]
    walls = {}
    x_own, r_own = engine.atoms("x"), engine.atoms("radius")
    for wall_id in wall_ids:
        arr = engine.fix_per_atom_array(wall_id)
        touching = np.nonzero(arr[:, 0] != 0)[0]
        gap = np.linalg.norm(x_own[touching] - arr[touching, 4:7], axis=1)
        walls[wall_id] = WallContacts(touching, r_own[touching] - gap)
    t_read = time.perf_counter() - t_start
    local = LocalGraph(nlocal=nlocal, tag=np.array(engine.atoms("id", ghosts=True), dtype=np.int64),
                       x=np.array(engine.atoms("x", ghosts=True)),
                       radius=np.array(engine.atoms("radius", ghosts=True)),
                       mass=np.array(engine.atoms("rmass", ghosts=True)),
                       type=np.array(engine.atoms("type", ghosts=True), dtype=np.int64),
                       i=i, j=j, distance=dist, walls=walls, comm=engine.comm, exchange=exchange,
                       _pair_geometry=found[3:] if len(found) == 5 else None, halo_generation=halo_generation)
    if timings is not None:
        timings["contacts"] = timings.get("contacts", 0.0) + t_read
        timings["assembly"] = timings.get("assembly", 0.0) + time.perf_counter() - t_start - t_read
    return ContactGraph(local)


def _contacts_from_computes(engine):
    """Touching pairs from ``compute property/local`` + ``pair/local`` (tags), as local slots:
    the own atom if this rank owns the tag, else one of its ghost slots."""
    got = engine.contacts()
    tags = engine.atoms("id", ghosts=True)
    nlocal = engine.nlocal
    size = max(int(tags.max()) if len(tags) else 0, int(got.tag_j.max()) if len(got) else 0) + 1
    slot = np.full(size, -1, dtype=np.int64)
    slot[tags[nlocal:]] = np.arange(nlocal, len(tags))
    slot[tags[:nlocal]] = np.arange(nlocal)   # an own atom wins over its periodic images
    i, j = slot[got.tag_i], slot[got.tag_j]
    keep = (i >= 0) & (j >= 0) & (i != j)
    return i[keep], j[keep], got.distance[keep]


def by_tag(comm, tags: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Per-atom values of every rank in one array indexed by atom tag (rows of absent tags
    are zero). Independent of the decomposition and of LAMMPS's local atom order, which
    change when LAMMPS re-neighbours, so iterates of a window can be compared element-wise.

    Parameters
    ----------
    comm : mpi4py communicator
    tags : ndarray
        This rank's atom IDs.
    values : ndarray
        This rank's per-atom values.

    Returns
    -------
    ndarray
        Indexed by tag, the same on every rank (collective).
    """
    tags = _gather(comm, tags)
    values = _gather(comm, values)
    out = np.zeros((int(tags.max()) + 1 if len(tags) else 1,) + values.shape[1:])
    out[tags] = values
    return out
