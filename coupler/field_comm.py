"""The plugin's field communication and compiled field kernels, through ctypes: fix SINTER/COMM
(fixes/plugin/fix_sinter_comm.h) and the kernels beside it (sinter_kernels.cpp, sinter_cluster.cpp,
sinter_precond.cpp, sinter_stagger_state.cpp).

Only :class:`coupler.engine.Engine` makes a :class:`FieldComm` (``Engine.field_comm``): it holds the
LAMMPS instance's C handle, never the LAMMPS object, so the engine stays the one gate to LAMMPS
(tests/test_architecture.py). The fixes reach these calls as ``ctx.engine.field_comm``.
"""
from __future__ import annotations

import itertools
import weakref

import numpy as np

FIELD_COMM_FIX = "sinter_field_comm"   # the plugin's SINTER/COMM (Engine.field_comm)
_TOPOLOGIES = itertools.count()   # FieldComm.topology numbers, unique in the process
#: FieldComm.contacts' arrays hold the last count plus 1/CONTACT_MARGIN of it (and 64): a graph
#: whose contacts grew by more makes the plugin walk the neighbour list twice
CONTACT_MARGIN = 16


class FieldComm:
    """Ghost exchange and contact finding of the plugin's fix SINTER/COMM (ctypes on the loaded
    plugin library; fixes/plugin/fix_sinter_comm.h). Every rank calls every method together.

    Parameters
    ----------
    handle : int
        The LAMMPS instance's C handle.
    library : str
        The plugin library's path.
    """

    #: how the compiled kernels and CG exchange ghost values (fixes/plugin/sinter_kernels.h):
    #: decided per graph by :meth:`exchange_mode`, the same on every rank
    EXCHANGE_MODES = {"none": 0, "direct": 1, "lammps": 2}

    def __init__(self, handle, library: str):
        import ctypes

        lib = ctypes.CDLL(str(library), mode=ctypes.RTLD_GLOBAL)
        self._handle, self._id = handle, FIELD_COMM_FIX.encode()
        self._forward, self._reverse = lib.sinter_comm_forward, lib.sinter_comm_reverse
        self._forward.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_void_p]
        self._reverse.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_void_p, ctypes.c_int]
        self._counts = lib.sinter_comm_counts
        self._counts.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_void_p]
        self._fill = lib.sinter_contacts_fill
        self._fill.restype = ctypes.c_long
        self._fill.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_long] + [ctypes.c_void_p] * 5
        self._slots_same = lib.sinter_contacts_slots_same
        self._slots_same.restype = ctypes.c_int
        self._slots_same.argtypes = [ctypes.c_void_p, ctypes.c_char_p]
        self._halo = lib.sinter_contacts_halo
        self._halo.restype = ctypes.c_int
        self._halo.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_void_p, ctypes.c_long]
        self._contact_capacity = 0   # the arrays of the next find: the last count and a margin
        self._contact_buffers: dict[str, np.ndarray] = {}   # contacts' arrays, reused when free (_free_buffer)
        # the last topology's index arrays (read-only) and its number (see contacts())
        self._pairs, self.topology = None, None
        # the direct halo: how many were built (one per contacts() call, on every rank alike) and
        # whether the last one was built on every rank (the plugin agrees it): a graph of the
        # last call's contacts may use it (exchange_mode)
        self.halo_generation, self.halo_built = 0, False
        self._reach_memo = None   # exchange_mode's: (weakref to a graph's j, its sizes, whether j reaches a ghost)
        self._pcg = lib.sinter_pcg_preconditioned
        self._pcg.restype = ctypes.c_int
        self._pcg.argtypes = ([ctypes.c_void_p, ctypes.c_char_p, ctypes.c_long] + [ctypes.c_void_p] * 3
                              + [ctypes.c_long, ctypes.c_long] + [ctypes.c_void_p] * 5
                              + [ctypes.c_double, ctypes.c_long, ctypes.c_int, ctypes.c_double, ctypes.c_long]
                              + [ctypes.c_int, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p])
        self._components = lib.sinter_components
        self._components.restype = ctypes.c_long
        self._components.argtypes = [ctypes.c_long] + [ctypes.c_void_p] * 3 + [ctypes.c_long, ctypes.c_void_p]
        self._cluster_max = lib.sinter_cluster_max
        self._cluster_max.restype = ctypes.c_int
        self._cluster_max.argtypes = ([ctypes.c_void_p, ctypes.c_char_p, ctypes.c_long] + [ctypes.c_void_p] * 3
                                      + [ctypes.c_long] * 3 + [ctypes.c_void_p] * 2)
        self._apply, self._sum = lib.sinter_laplacian_apply, lib.sinter_contact_sum
        self._apply.restype = self._sum.restype = None
        self._apply.argtypes = self._sum.argtypes = ([ctypes.c_long] + [ctypes.c_void_p] * 4
                                                     + [ctypes.c_long, ctypes.c_void_p])
        self._neighbor_state = lib.sinter_neighbor_state
        self._neighbor_state.restype = ctypes.c_int
        self._neighbor_state.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        self._contact_state = lib.sinter_contact_state
        self._contact_state.restype = ctypes.c_int
        self._contact_state.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int, ctypes.POINTER(ctypes.c_char_p)]
        self._tallies_save, self._tallies_restore = lib.sinter_tallies_save, lib.sinter_tallies_restore
        self._tallies_save.restype = self._tallies_restore.restype = ctypes.c_int
        self._tallies_save.argtypes = self._tallies_restore.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        self._bind_kernels(lib)

    def contact_state(self, action: str, fix_ids) -> None:
        """``fix_modify ID checkpoint save|restore`` of the plugin fixes ``fix_ids``, called
        directly (fixes/plugin/sinter_stagger_state.cpp). Collective only as the fixes are.

        Parameters
        ----------
        action : str
            save | restore.
        fix_ids : sequence of str
        """
        import ctypes

        ids = (ctypes.c_char_p * len(fix_ids))(*(f.encode() for f in fix_ids))
        if self._contact_state(self._handle, {"save": 0, "restore": 1}[action], len(fix_ids), ids) != 0:
            raise RuntimeError(f"contact state {action}: a fix of {list(fix_ids)} is missing or refused")

    def tallies(self, saved: np.ndarray | None = None) -> np.ndarray | None:
        """The pair style's energy and virial tallies of the current step, saved (``saved``
        None) or put back with the step marked as tallied (fixes/plugin/sinter_tallies.cpp): what
        LAMMPS's thermo line reads of a checkpoint's step, so a pass after its restore needs no
        set-up. Rank-local; the answer (saved or not) is the same on every rank.

        Parameters
        ----------
        saved : ndarray, optional
            What an earlier call without it returned, to put back.

        Returns
        -------
        ndarray or None
            Saving: the 8 tallies (eng_vdwl, eng_coul, virial), or None if this step's forces
            did not tally both or the thermo reads more than the pair style's tallies (KSpace,
            bonded styles, fix_modify energy/virial yes, a compute pair). Putting back:
            ``saved``, or None if the styles changed since (nothing put back).
        """
        if saved is None:
            out = np.zeros(8)
            return out if self._tallies_save(self._handle, out.ctypes.data) == 1 else None
        return saved if self._tallies_restore(self._handle, saved.ctypes.data) == 0 else None

    def neighbor_state(self) -> int | None:
        """A 64-bit fingerprint of this rank's neighbour state: the pair style's list, the
        positions of the last build, the atom and ghost order, the build and sort schedule
        (fixes/plugin/sinter_neighbor_state.cpp). None without a pair style's own list.

        Returns
        -------
        int or None
        """
        out = np.zeros(1, dtype=np.uint64)
        if self._neighbor_state(self._handle, out.ctypes.data) != 0:
            return None
        return int(out[0])

    @staticmethod
    def _checked(values: np.ndarray) -> np.ndarray:
        if values.dtype != np.float64 or not values.flags.c_contiguous or values.ndim != 1:
            raise TypeError("ghost exchange needs a contiguous 1-d float64 array")
        return values

    def forward(self, values: np.ndarray) -> None:
        """Owners' values to their ghost slots, in place (``values``: nlocal + nghost doubles).

        Parameters
        ----------
        values : ndarray of float64
        """
        if self._forward(self._handle, self._id, self._checked(values).ctypes.data) != 0:
            raise RuntimeError("fix SINTER/COMM is missing")

    def reverse(self, values: np.ndarray, take_max: bool = False) -> None:
        """Ghost slots added (or, ``take_max``, maxed) into their owners, in place.

        Parameters
        ----------
        values : ndarray of float64
            nlocal + nghost doubles.
        take_max : bool
            Max instead of sum.
        """
        if self._reverse(self._handle, self._id, self._checked(values).ctypes.data, int(take_max)) != 0:
            raise RuntimeError("fix SINTER/COMM is missing")

    def counts(self) -> tuple[int, int, int]:
        """Values packed by forward comms, by reverse comms, and exchanges so far (this rank;
        periodic images on the same rank are copies, counted too).

        Returns
        -------
        (int, int, int)
        """
        out = np.zeros(3, dtype=np.int64)
        self._counts(self._handle, self._id, out.ctypes.data)
        return int(out[0]), int(out[1]), int(out[2])

    def contacts(self):
        """This rank's touching pairs from the pair style's neighbour list (each pair once over
        all ranks): local index i (owned), partner j (owned or its ghost slot), distance (m),
        contact radius a (m) and area (m^2) of eq 7-12.

        While the topology (nlocal, the slots' atom IDs, the pairs) stays as at the last call,
        i and j are the last call's arrays (read-only) and keep their number (:meth:`topology_of`);
        a new topology gets a new number, unique in the process.

        Returns
        -------
        (ndarray, ndarray, ndarray, ndarray, ndarray) or None
            None when the pair style has no neighbour list of its own (e.g. hybrid).
        """
        while True:   # the plugin writes into these arrays; too small: it counts, and again
            capacity = self._contact_capacity
            i, j = (self._free_buffer(name, capacity, np.int64) for name in ("i", "j"))
            d, a, area = (self._free_buffer(name, capacity, np.float64) for name in ("d", "a", "area"))
            n = self._fill(self._handle, self._id, capacity, i.ctypes.data, j.ctypes.data, d.ctypes.data,
                           a.ctypes.data, area.ctypes.data)
            if n < 0:
                self._pairs = self.topology = None
                return None
            # a margin for contacts that form before the next find: a larger count costs a second pass
            self._contact_capacity = max(self._contact_capacity, n + n // CONTACT_MARGIN + 64)
            if n <= capacity:   # views of the first n: the pages of the margin are never touched
                break
        i, j = i[:n], j[:n]
        # the compiled CG's direct halo for these partners (collective: once per call on every
        # rank, whichever rank needed a second pass above)
        self.halo_built = self._halo(self._handle, self._id, j.ctypes.data, n) == 1
        self.halo_generation += 1
        kept = self._pairs
        if (kept is None or self._slots_same(self._handle, self._id) != 1 or len(kept[0]) != n
                or not np.array_equal(kept[0], i) or not np.array_equal(kept[1], j)):
            i.flags.writeable = j.flags.writeable = False   # shared by the graphs of this topology
            self._pairs, self.topology = (i, j), next(_TOPOLOGIES)
        return (*self._pairs, d[:n], a[:n], area[:n])

    def _free_buffer(self, name: str, capacity: int, dtype) -> np.ndarray:
        """The kept array ``name`` of :meth:`contacts` if nothing else holds it, else a new one
        (kept from now on). A graph of an earlier call that is still alive holds views of its
        arrays (a view holds its base: the reference count shows it), so its values are never
        overwritten; the arrays of a released graph are written again instead of fresh pages
        (at 1e4: ~470 minor page faults, ~0.5 ms per call)."""
        import sys

        kept = self._contact_buffers.get(name)
        # referenced by the dict, ``kept`` and getrefcount's argument only: free
        if kept is not None and len(kept) == capacity and kept.dtype == dtype and sys.getrefcount(kept) <= 3:
            return kept
        kept = self._contact_buffers[name] = np.empty(capacity, dtype=dtype)
        return kept

    def exchange_mode(self, g) -> int:
        """How the compiled kernels and CG exchange ghost values for the contacts of a local
        graph g (:attr:`EXCHANGE_MODES`): "none" on one rank when no contact reaches a ghost
        slot (no ghost value is read, every ghost row of a sum is zero), "direct" while g's
        contacts are those the direct halo was last built for (``g.halo_generation``, built on
        every rank), else "lammps" (every ghost). Decided from numbers every rank holds alike
        (the communicator's size, the halo's build count and its agreed success), so the same
        on every rank without a reduction; the pass over the contacts of "none" once per pair
        arrays (kept while the topology is).

        Parameters
        ----------
        g : coupler.graph.LocalGraph

        Returns
        -------
        int
        """
        modes = self.EXCHANGE_MODES
        if g.comm.Get_size() == 1:
            memo = self._reach_memo
            if memo is None or memo[0]() is not g.j or memo[1] != (g.nlocal, g.n, len(g.i)):
                reaches = len(g.i) > 0 and max(int(g.i.max()), int(g.j.max())) >= g.nlocal
                memo = self._reach_memo = (weakref.ref(g.j), (g.nlocal, g.n, len(g.i)), reaches)
            if not memo[2]:
                return modes["none"]
        current = g.halo_generation is not None and g.halo_generation == self.halo_generation and self.halo_built
        return modes["direct"] if current else modes["lammps"]

    def topology_of(self, i) -> int | None:
        """The topology number of a graph whose pairs' first ends are ``i``: a key for what
        depends on the topology alone (e.g. fixes.distributed.cluster_max's memo).

        Parameters
        ----------
        i : ndarray
            A graph's ``i``.

        Returns
        -------
        int or None
            The number if ``i`` is the array :meth:`contacts` hands out now; None otherwise (an
            older topology, or pairs from elsewhere).
        """
        return self.topology if self._pairs is not None and i is self._pairs[0] else None

    def pcg(self, i, j, w, nslots: int, free, extra, diagonal, b, x0, rtol: float, maxiter: int,
            preconditioner: str = "jacobi", omega: float = 1.0, pattern_key: int | None = None,
            mode: int = -1, true_residual: bool = True):
        """Preconditioned CG of (diag(extra) + L)_FF x = b on own rows, compiled, with LAMMPS's
        ghost exchange and MPI reductions inside (collective; fixes/distributed.py pcg is the same
        algorithm in numpy, fixes/plugin/sinter_precond.h the preconditioners).

        Parameters
        ----------
        i, j : ndarray of int64
            Contacts (slots).
        w : ndarray of float64
            Contact weights.
        nslots : int
            Own + ghost slots.
        free : ndarray of bool, shape (nlocal,)
            Unknowns.
        extra, diagonal, b, x0 : ndarray of float64, shape (nlocal,)
            Added diagonal, the full diagonal, right-hand side, warm start.
        rtol : float
            Target ||b - A x|| / ||b||.
        maxiter : int
        preconditioner : {"jacobi", "ic0", "mic0", "dic", "mdic"}
            Block Jacobi over ranks with, on each rank's block, its diagonal, its incomplete
            Cholesky factor, the modified one (relaxation ``omega``), or the diagonal-only
            factor, plain or modified (run in Eisenstat's form; fixes/plugin/sinter_precond.h).
        omega : float
            MIC0's and MDIC's relaxation (dimensionless, 0..1).
        pattern_key : int, optional
            A number that names these contacts: the preconditioner keeps its sparsity pattern
            while it and the free rows stay the same (default: :meth:`topology_of` ``i``; -1 or
            no number: rebuilt at every call).
        mode : int
            The ghost exchanges (:attr:`EXCHANGE_MODES`, as :meth:`exchange_mode` decides them,
            the same on every rank), or -1: the plugin
            decides (a pass over the contacts and, on more ranks, one reduction).
        true_residual : bool
            False (Jacobi): ``residual`` is the CG recurrence's at its last iteration (what the
            convergence test read), one product and one reduction fewer; True: the answer's.

        Returns
        -------
        x : ndarray
        status : int
            0 converged, 1 iteration cap, 2 not SPD.
        stats : dict
            iterations, reductions, reduced (doubles), resets (pivots reset), and this rank's
            seconds in setup, precondition, product (without exchanges), exchange, reduce, total;
            pattern_builds: how often this preconditioner's sparsity pattern was built so far.
        residual : float
            The relative residual of x (true, or with ``true_residual`` False the recurrence's).
        """
        from fixes.plugin import PRECONDITIONERS   # the plugin's numbering of them

        if pattern_key is None:
            pattern_key = self.topology_of(i)
        i, j = np.ascontiguousarray(i, dtype=np.int64), np.ascontiguousarray(j, dtype=np.int64)
        mask = np.ascontiguousarray(free, dtype=np.uint8)
        arrays = [self._checked(np.ascontiguousarray(a, dtype=float)) for a in (w, extra, diagonal, b)]
        x = np.array(x0, dtype=float)
        stats, residual = np.zeros(11, dtype=np.int64), np.zeros(1)
        status = self._pcg(self._handle, self._id, len(i), i.ctypes.data, j.ctypes.data, arrays[0].ctypes.data,
                           len(mask), nslots, mask.ctypes.data, arrays[1].ctypes.data, arrays[2].ctypes.data,
                           arrays[3].ctypes.data, x.ctypes.data, float(rtol), int(maxiter),
                           PRECONDITIONERS.index(preconditioner), float(omega),
                           -1 if pattern_key is None else int(pattern_key), int(mode), int(bool(true_residual)),
                           stats.ctypes.data,
                           residual.ctypes.data)
        if status == -1:
            raise RuntimeError("fix SINTER/COMM is missing")
        counts = dict(zip(("iterations", "reductions", "reduced", "resets"), (int(s) for s in stats[:4])))
        counts.update(zip(("setup", "precondition", "product", "exchange", "reduce", "total"), stats[4:10] * 1e-9))
        counts["pattern_builds"] = int(stats[10])
        return x, int(status), counts, float(residual[0])

    def components(self, i, j, connected, n: int) -> tuple[int, np.ndarray]:
        """Connected components of n slots joined by the contacts where ``connected``, compiled.

        Parameters
        ----------
        i, j : ndarray of int64
        connected : ndarray of bool
        n : int

        Returns
        -------
        (int, ndarray of int64)
            The count and each slot's label.
        """
        i, j = np.ascontiguousarray(i, dtype=np.int64), np.ascontiguousarray(j, dtype=np.int64)
        mask = np.ascontiguousarray(connected, dtype=np.uint8)
        label = np.empty(n, dtype=np.int64)
        count = self._components(len(i), i.ctypes.data, j.ctypes.data, mask.ctypes.data, n, label.ctypes.data)
        return int(count), label

    def cluster_max(self, i, j, connected, nslots: int, values: np.ndarray) -> tuple[np.ndarray, int]:
        """Per own atom, the maxima of ``values`` over its contact cluster across ranks, compiled
        (collective: ghost exchanges and one max-reduction per pass; fixes/plugin/sinter_cluster.h).

        Parameters
        ----------
        i, j : ndarray of int64
            Contacts (slots).
        connected : ndarray of bool
            Which contacts join their ends.
        nslots : int
            Own + ghost slots.
        values : ndarray, shape (nlocal, k)
            Non-negative indicators.

        Returns
        -------
        (ndarray, int)
            The maxima (nlocal, k) and the passes made (= reductions).
        """
        i, j = np.ascontiguousarray(i, dtype=np.int64), np.ascontiguousarray(j, dtype=np.int64)
        mask = np.ascontiguousarray(connected, dtype=np.uint8)
        out = np.array(values, dtype=float, order="C")
        passes = np.zeros(1, dtype=np.int64)
        if self._cluster_max(self._handle, self._id, len(i), i.ctypes.data, j.ctypes.data, mask.ctypes.data,
                             out.shape[0], nslots, out.shape[1], out.ctypes.data, passes.ctypes.data) != 0:
            raise RuntimeError("fix SINTER/COMM is missing")
        return out, int(passes[0])

    def laplacian_apply(self, i: np.ndarray, j: np.ndarray, w: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Per slot, sum over its contacts of w (x_slot - x_other), compiled (no LAMMPS call).

        Parameters
        ----------
        i, j : ndarray of int64
            Contacts (slots).
        w : ndarray of float64
            Weights.
        x : ndarray of float64
            Per slot.

        Returns
        -------
        ndarray
            Per slot.
        """
        i, j = np.ascontiguousarray(i, dtype=np.int64), np.ascontiguousarray(j, dtype=np.int64)
        y = np.empty(len(x))
        self._apply(len(i), i.ctypes.data, j.ctypes.data, self._checked(w).ctypes.data,
                    self._checked(x).ctypes.data, len(x), y.ctypes.data)
        return y

    def contact_sum(self, i: np.ndarray, j: np.ndarray, vi: np.ndarray, vj: np.ndarray, n: int) -> np.ndarray:
        """Per slot, the sum of vi over contacts whose end i it is plus vj over those whose end j.

        Parameters
        ----------
        i, j : ndarray of int64
        vi, vj : ndarray of float64
        n : int
            Slots.

        Returns
        -------
        ndarray
        """
        i, j = np.ascontiguousarray(i, dtype=np.int64), np.ascontiguousarray(j, dtype=np.int64)
        y = np.empty(n)
        self._sum(len(i), i.ctypes.data, j.ctypes.data, self._checked(vi).ctypes.data, self._checked(vj).ctypes.data,
                  n, y.ctypes.data)
        return y

    # ---- the compiled field kernels (fixes/plugin/sinter_kernels.h) ---------------------------
    def _bind_kernels(self, lib) -> None:
        import ctypes

        c_long, c_ptr = ctypes.c_long, ctypes.c_void_p
        self._conductance = lib.sinter_pair_conductance
        self._conductance.restype = ctypes.c_int
        self._conductance.argtypes = [ctypes.c_int, c_long] + [c_ptr] * 6
        self._adjacency_degree = lib.sinter_adjacency_degree
        self._adjacency_degree.restype = ctypes.c_int
        self._adjacency_degree.argtypes = ([c_ptr, ctypes.c_char_p, ctypes.c_int, c_long] + [c_ptr] * 3
                                           + [c_long, c_long] + [c_ptr] * 3)
        self._prepare, self._finish = lib.sinter_trapezoid_prepare, lib.sinter_trapezoid_finish
        self._prepare.restype = self._finish.restype = ctypes.c_int
        head = [c_ptr, ctypes.c_char_p, ctypes.c_int, c_long, c_ptr, c_ptr, c_ptr, c_long, c_long, c_long,
                c_ptr, c_ptr, c_ptr, c_ptr]
        self._prepare.argtypes = head + [c_ptr] * 5 + [ctypes.c_double] + [c_ptr] * 7
        self._finish.argtypes = head + [c_ptr] * 6
        self._heat_rate = lib.sinter_heat_rate
        self._heat_rate.restype = ctypes.c_int
        self._heat_rate.argtypes = head[:-1] + [c_ptr] * 4

    LAWS = ("zohdi", "radius")

    def pair_conductance(self, law: str, i, j, k_slots, a, d) -> np.ndarray:
        """G_ij (W/K) of every contact, compiled (fixes/thermal.py pair_conductance's laws).

        Parameters
        ----------
        law : {"zohdi", "radius"}
        i, j : ndarray of int64
            Contacts (slots).
        k_slots : ndarray of float64
            Conductivity (W/(m K)) per slot.
        a, d : ndarray of float64
            Contact radius and centre distance (m) per contact.

        Returns
        -------
        ndarray
        """
        if law not in self.LAWS:
            raise ValueError(f"unknown conductance law {law!r}; use one of {self.LAWS}")
        i, j = np.ascontiguousarray(i, dtype=np.int64), np.ascontiguousarray(j, dtype=np.int64)
        arrays = [np.ascontiguousarray(v, dtype=float) for v in (k_slots, a, d)]
        out = np.empty(len(i))
        self._conductance(self.LAWS.index(law), len(i), i.ctypes.data, j.ctypes.data,
                          *(v.ctypes.data for v in arrays), out.ctypes.data)
        return out

    def adjacency_degree(self, i, j, w, x_own, nslots: int, mode: int = 2) -> tuple[np.ndarray, np.ndarray]:
        """Per own atom, the sum over its contacts of w x_(other end) (x spread to the ghost
        slots) and of w, both folded from ghost rows, in one compiled pass (collective): eq 42's
        right-hand side and diagonal (fixes/plugin/sinter_kernels.h sinter_adjacency_degree).

        Parameters
        ----------
        i, j : ndarray of int64
            Contacts (slots).
        w : ndarray of float64
            Weights.
        x_own : ndarray of float64, shape (nlocal,)
            Per own atom.
        nslots : int
            Own + ghost slots.
        mode : int
            The ghost exchanges (:attr:`EXCHANGE_MODES`) of the contacts' graph,
            :meth:`exchange_mode`, the same on every rank).

        Returns
        -------
        adjacency, degree : ndarray, shape (nlocal,)
        """
        i, j = np.ascontiguousarray(i, dtype=np.int64), np.ascontiguousarray(j, dtype=np.int64)
        w, x = np.ascontiguousarray(w, dtype=float), np.ascontiguousarray(x_own, dtype=float)
        adjacency, degree = np.empty(len(x)), np.empty(len(x))
        if self._adjacency_degree(self._handle, self._id, int(mode), len(i), i.ctypes.data, j.ctypes.data,
                                  w.ctypes.data, len(x), nslots, x.ctypes.data, adjacency.ctypes.data,
                                  degree.ctypes.data) != 0:
            raise RuntimeError("fix SINTER/COMM is missing")
        return adjacency, degree

    def _network_arguments(self, i, j, G, nslots, wall_p, wall_g, wall_t, held, mode) -> list:
        """The leading ctypes arguments of both halves of the heat step; the arrays are kept
        alive by the returned list (its last element)."""
        keep = [np.ascontiguousarray(i, dtype=np.int64), np.ascontiguousarray(j, dtype=np.int64),
                np.ascontiguousarray(G, dtype=float), np.ascontiguousarray(wall_p, dtype=np.int64),
                np.ascontiguousarray(wall_g, dtype=float), np.ascontiguousarray(wall_t, dtype=float),
                np.ascontiguousarray(held, dtype=np.uint8)]
        ci, cj, w, wp, wg, wt, mask = keep
        # the contact count is element 3 (trapezoid_prepare sizes phi G by it)
        return [self._handle, self._id, int(mode), len(ci), ci.ctypes.data, cj.ctypes.data, w.ctypes.data, len(mask),
                nslots,
                len(wp), wp.ctypes.data, wg.ctypes.data, wt.ctypes.data, mask.ctypes.data, keep]

    def trapezoid_prepare(self, i, j, G, nslots: int, wall_p, wall_g, wall_t, held, held_value, capacity_rate,
                          theta_now, rate_now, joule, phi: float, mode: int = 2):
        """The first half of an implicit heat step (eq 36) on own rows, compiled and collective:
        the CG's operator and right-hand side (fixes/plugin/sinter_kernels.h; fixes/local_solves.py
        trapezoidal_step_local is the same arithmetic in numpy).

        Parameters
        ----------
        i, j : ndarray of int64
            Contacts (slots).
        G : ndarray of float64
            Conductances (W/K).
        nslots : int
            Own + ghost slots.
        wall_p : ndarray of int64
            Own atom of each wall contact.
        wall_g, wall_t : ndarray of float64
            Its conductance (W/K) and wall temperature (K).
        held : ndarray of bool, shape (nlocal,)
        held_value, capacity_rate, theta_now, rate_now, joule : ndarray, shape (nlocal,)
            K, W/K (m C / dt), K, W, W.
        phi : float
        mode : int
            The ghost exchanges (:attr:`EXCHANGE_MODES`) of the contacts' graph,
            :meth:`exchange_mode`, the same on every rank).

        Returns
        -------
        w : ndarray, shape (m,)
            phi G (W/K).
        extra, diagonal, rhs, x0 : ndarray, shape (nlocal,)
            The added and the full diagonal (W/K), the right-hand side (W), the warm start (K).
        slots : ndarray, shape (nslots,)
            theta* per slot (K), for :meth:`trapezoid_finish`.
        rate_base : ndarray, shape (nlocal,)
            The heat rate at theta* without the Joule heat (W): rate_base + joule is the rate
            the right-hand side used, bitwise.
        """
        args = self._network_arguments(i, j, G, nslots, wall_p, wall_g, wall_t, held, mode)
        own = [np.ascontiguousarray(v, dtype=float) for v in (held_value, capacity_rate, theta_now, rate_now, joule)]
        nlocal = len(own[0])
        w, slots = np.empty(args[3]), np.empty(nslots)
        extra, diagonal, rhs, x0, base = (np.empty(nlocal) for _ in range(5))
        if self._prepare(*args[:-1], *(v.ctypes.data for v in own), float(phi),
                         *(v.ctypes.data for v in (w, extra, diagonal, rhs, x0, slots, base))) != 0:
            raise RuntimeError("fix SINTER/COMM is missing")
        return w, extra, diagonal, rhs, x0, slots, base

    def trapezoid_finish(self, i, j, G, nslots: int, wall_p, wall_g, wall_t, held, joule, x, slots,
                         with_rate: bool = True, mode: int = 2):
        """The second half: theta^{n+1} = theta* + x on free rows, its heat rate and wall power
        (compiled, collective; ``with_rate`` False: theta^{n+1} only, rate and wall power None,
        no exchange).

        Parameters
        ----------
        i, j, G, nslots, wall_p, wall_g, wall_t, held
            As :meth:`trapezoid_prepare`.
        joule : ndarray, shape (nlocal,)
            H^{n+1} (W).
        x : ndarray, shape (nlocal,)
            The solve's increment (K).
        slots : ndarray, shape (nslots,)
            :meth:`trapezoid_prepare`'s theta* (overwritten).
        with_rate : bool
            False: theta^{n+1} only.
        mode : int
            As :meth:`trapezoid_prepare`.

        Returns
        -------
        theta, rate, wall_power : ndarray, shape (nlocal,)
            K, W, W.
        """
        args = self._network_arguments(i, j, G, nslots, wall_p, wall_g, wall_t, held, mode)
        joule, x = np.ascontiguousarray(joule, dtype=float), np.ascontiguousarray(x, dtype=float)
        theta = np.empty(len(x))
        rate, walls = (np.empty(len(x)), np.empty(len(x))) if with_rate else (None, None)
        if self._finish(*args[:-1], joule.ctypes.data, x.ctypes.data, self._checked(slots).ctypes.data,
                        theta.ctypes.data, *((rate.ctypes.data, walls.ctypes.data) if with_rate else (None, None))) != 0:
            raise RuntimeError("fix SINTER/COMM is missing")
        return theta, rate, walls

    def heat_rate(self, i, j, G, nslots: int, wall_p, wall_g, wall_t, joule, theta, mode: int = 2):
        """(Q + H) per own atom at the own temperatures theta and its walls' part (compiled,
        collective; the operations of :meth:`trapezoid_finish`'s rate).

        Parameters
        ----------
        i, j, G, nslots, wall_p, wall_g, wall_t
            As :meth:`trapezoid_prepare`.
        joule, theta : ndarray, shape (nlocal,)
            W, K.
        mode : int
            As :meth:`trapezoid_prepare`.

        Returns
        -------
        rate, wall_power : ndarray, shape (nlocal,)
            W, W.
        """
        args = self._network_arguments(i, j, G, nslots, wall_p, wall_g, wall_t, np.zeros(0, dtype=bool), mode)
        joule, theta = np.ascontiguousarray(joule, dtype=float), np.ascontiguousarray(theta, dtype=float)
        rate, walls = np.empty(len(theta)), np.empty(len(theta))
        head = args[:7] + [len(theta)] + args[8:13]
        if self._heat_rate(*head, joule.ctypes.data, theta.ctypes.data, rate.ctypes.data, walls.ctypes.data) != 0:
            raise RuntimeError("fix SINTER/COMM is missing")
        return rate, walls
