"""``fix ID group sinter/bond``: the paper's adhesive bonds between particles (eq 18-19).

Syntax (keywords in any order)::

    fix ID group sinter/bond eps_star E K_b KB [p PB] [rupture STRAIN|none] [soften SOFTEN-ID]

- ``eps_star`` E: a bond forms between two touching particles of the fix group when their
  normalised overlap |eps_ij| exceeds E, eps_ij = (d - (R_i + R_j)) / (R_i + R_j) (eq 3, 18).
- ``K_b`` KB: bond stiffness (N/m^2; the paper: 1e5 or 1e6), ``p`` PB its exponent p_b (default 2).
- ``rupture`` STRAIN: a bond breaks when the pair is stretched to eps_ij > STRAIN (default: E, a
  bond survives a stretch as large as the overlap that formed it); ``none``: bonds never break.
- ``soften`` SOFTEN-ID: K_b(theta) = KB * 2 s_i s_j / (s_i + s_j), s the stiffness factors of that
  ``sinter/soften`` fix (the pair rule of ``pair_style granular/soften``); without it K_b is constant.

Force (eq 18-19): Psi_bond_ij = K_b(theta) |eps_ij|^p_b A_ij n_ij, acting to hold the pair
together: on i it points from i to j, on j the opposite (N). The OCR leaves open what a bond
does once the pair separates; decided here: A_ij is the neck area at formation (eq 7-12 at the
overlap of the accepted state in which the bond formed) and is kept for the bond's life, so the
bond keeps pulling while the pair is stretched (|eps| then measures the stretch) until the
rupture strain. While the pair still overlaps the bond adds its pull to the contact law (the
paper's model: eq 18-19 act beside eq 2), vanishing at eps = 0 and growing again with stretch.

Stages (Algorithm 1): bonds form only in accepted states (``setup``: the initial state, and
``accept``, from the contact graph of the accepted positions), so they are part of the state a
window starts from; the bond list is constant inside a window (``mechanics_inputs``; the fix does
not declare ``feeds_mechanics``: nothing it feeds changes between the iterations of a window, the
softened K_b reads the stiffness factor that ``sinter/soften`` feeds and compares). Ruptures
happen inside a window, at the mechanics step the strain is exceeded: a re-run of the window's
mechanics (``before_mechanics`` of the next iteration) and a rejected window (``reject``) forget
them; ``accept`` commits them. The forces are computed by compiled code inside LAMMPS's force
loop: the plugin's ``fix ID_bonds all SINTER/BONDS`` (fixes/plugin/fix_sinter_bonds.cpp, post_force
at this fix's place in the fix list), which holds a copy of the bond list (atom tags, neck area,
R_i + R_j: radii are constant in this model), handed over through the plugin's C entry points
whenever the list changes (accept, restart) -- no Python call per mechanics step. The list is
the same on every rank; each rank finds both ends among its local and ghost atoms by tag and adds
the force on its own local atoms only (no reverse communication), the separation taken by the
minimum image in periodic dimensions; the rupture flags are read back at accept. On more than one
rank a bond's partner must be a ghost: the ghost cutoff (``comm_modify cutoff``) must cover the
longest bond, 2 R_max (1 + rupture); this is checked when the coupled run starts.

coupling.csv column ``bonds``; summary.json ``bonds``, ``bonds_formed``, ``bonds_ruptured``;
``state()``/``load_state()`` carry the bond list and the counters for restarts.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
from mpi4py import MPI

from coupler import api
from fixes.base import SinterFix
from fixes.fix_soften import group_members_by_tag, in_group
from fixes.geometry import pair_contact_area

#: contacts per block of form_bonds' strain test (0.5 MiB per float temporary)
_PAIR_BLOCK = 1 << 16
from fixes.plugin import BondForces


@dataclass
class BondParams:
    """The keywords of ``fix ID group sinter/bond`` (module docstring), with their defaults.

    eps_star: |eps| at which a bond forms; stiffness: ``K_b`` (N/m^2); exponent: ``p`` p_b;
    rupture: the strain at which a bond breaks (default eps_star; inf for ``none``); soften_id:
    the sinter/soften fix whose factors soften K_b, or None.

    Parameters
    ----------
    eps_star : float
        eps*, the normalised overlap |eps_ij| (dimensionless) at which a bond forms (eq 18-19).
    stiffness : float
        K_b (N/m^2), the bond stiffness of Psi_bond = K_b |eps|^p_b n A (eq 19).
    exponent : float
        p_b (dimensionless), default 2.
    rupture : float
        The stretch strain (dimensionless) at which a bond breaks; default eps_star, inf: never.
    soften_id : str or None
        ID of the sinter/soften fix whose d_stiffness factors scale K_b.
    """

    eps_star: float | None = None
    stiffness: float | None = None
    exponent: float = 2.0
    rupture: float | None = None
    soften_id: str | None = None

    def validate(self, kw) -> None:
        """Required keywords present; the rupture strain defaults to eps_star."""
        if self.eps_star is None:
            raise kw.error("missing keyword eps_star (overlap |eps| at which a bond forms)")
        if self.stiffness is None:
            raise kw.error("missing keyword K_b (bond stiffness, N/m^2)")
        if self.rupture is None:
            self.rupture = self.eps_star


class BondFix(SinterFix):
    style = "bond"
    Params = BondParams
    provides = ("bonding",)
    # The bond list is an input of the mechanics, but it changes only at accept (between
    # windows), never between the iterations of one window, and the bond force reads no field
    # but the stiffness factor, which sinter/soften feeds (and compares) itself. Declaring True
    # would only forbid accepting at iteration 1, costing one more contact graph and thermal
    # solve per window for nothing (measured: coupler/bench/soften_bond.py, bond vs off).
    feeds_mechanics = False
    uses = ("stiffness",)   # K_b(theta) with 'soften ID'
    needs_plugin = True     # the bond forces are the plugin's fix SINTER/BONDS
    mask = api.SETUP | api.BEFORE_MECHANICS | api.AFTER_MECHANICS | api.ACCEPT | api.REJECT
    columns = (api.Column("bonds", "{:>7d}"),)
    outputs = (api.Output("bonds"), api.Output("bonds_formed"), api.Output("bonds_ruptured"))
    global_vector = (api.Global("bonds", "", "bonds now"), api.Global("bonds_formed", "", "bonds formed since the start"),
                     api.Global("bonds_ruptured", "", "bonds ruptured since the start"))
    #: (keyword, argument, physical dimension) of every number it reads (coupler/units.py)
    keyword_units = (("eps_star", "E", "1"), ("K_b", "KB", "pressure"), ("p", "PB", "1"), ("rupture", "STRAIN", "1"))

    def parse(self, kw) -> None:
        p = self.params
        while kw.more():
            word = kw.keyword()
            if word == "eps_star":
                p.eps_star = kw.float("eps_star", 0.0, 1.0, low_open=True)
            elif word == "K_b":
                p.stiffness = kw.float("K_b", 0.0)
            elif word in ("p", "p_b"):
                p.exponent = kw.float("p", 0.0, low_open=True)
            elif word == "rupture":
                if kw.peek() == "none":
                    kw.next_word("rupture")
                    p.rupture = math.inf
                else:
                    p.rupture = kw.float("rupture", 0.0, low_open=True)
            elif word == "soften":
                p.soften_id = kw.next_word("soften fix ID")
            else:
                raise kw.unknown(word)

    def init(self) -> None:
        # committed bonds (identical on every rank): tags (tag_i < tag_j) and neck areas (m^2)
        self.tag_i = np.zeros(0, dtype=np.int64)
        self.tag_j = np.zeros(0, dtype=np.int64)
        self.area = np.zeros(0)
        self.radius_sum = np.zeros(0)           # R_i + R_j (m): radii are constant in this model
        self.formed = self.ruptured = 0
        self.members = None
        self.engine = None
        self.prepared = False
        self._forces: BondForces | None = None   # the C++ bond forces (fix SINTER/BONDS)
        self._key_cache = None   # (tag_i, tag_j, their sorted keys): see _bonded_keys

    def check(self, scene) -> None:
        if self.soften_id is None:
            return
        named = [fx for fx in scene.fixes if fx.id == self.soften_id]
        if named and named[0].style != "soften":
            raise self.error(f"soften {self.soften_id}: fix {self.soften_id} is sinter/{named[0].style}, "
                             "not sinter/soften")
        if not named and not any(cls.style == "soften" for cls, _ in scene.declared):
            raise self.error(f"soften {self.soften_id}: no fix {self.soften_id} sinter/soften in the script")

    # ---- bond list -------------------------------------------------------------------------
    @property
    def count(self) -> int:
        return len(self.tag_i)

    @property
    def max_tag(self) -> int:
        return int(self.tag_j.max()) if self.count else 0

    def _keys(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """One int64 per unordered pair of tags (both < 2^31, as LAMMPS's default tagint)."""
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        return (lo.astype(np.int64) << 32) | hi.astype(np.int64)

    def _bonded_keys(self) -> np.ndarray:
        """The committed bonds' pair keys, sorted, computed once per bond list (its arrays are
        replaced, never changed in place, when bonds form, break or are loaded)."""
        cached = self._key_cache
        if cached is None or cached[0] is not self.tag_i or cached[1] is not self.tag_j:
            cached = self._key_cache = (self.tag_i, self.tag_j, np.sort(self._keys(self.tag_i, self.tag_j)))
        return cached[2]

    def form_bonds(self, graph) -> int:
        """New bonds in an accepted state: touching pairs of the group with |eps| > eps*.

        A new bond keeps the neck area A_ij (m^2, eq 7-12) and R_i + R_j (m) at formation
        (docs/model.md sec. 2); pairs already bonded are skipped. Each rank looks at its own
        touching pairs (each pair is on one rank) and only the new bonds are shared, so the
        list stays the same on every rank without gathering the contact graph (collective).

        Parameters
        ----------
        graph : coupler.graph.ContactGraph or LocalGraph
            The touching pairs of the accepted state (radius, distance in m; tags).

        Returns
        -------
        int
            The number of bonds formed.
        """
        g = getattr(graph, "local", graph)   # this rank's pairs
        # |eps_ij| in blocks of contacts (an accepted window's graph has ~3e5 contacts at 5e4
        # spheres: a whole-graph temporary is 2.4 MiB, a block's 0.5), tags and group
        # membership only for the pairs past eps*
        sel = []
        for start in range(0, len(g.i), _PAIR_BLOCK):
            block = slice(start, start + _PAIR_BLOCK)
            radius_sum = np.take(g.radius, g.i[block])
            overlap = np.take(g.radius, g.j[block])
            np.add(radius_sum, overlap, out=radius_sum)
            np.subtract(radius_sum, g.distance[block], out=overlap)
            np.divide(overlap, radius_sum, out=overlap)
            sel.append(start + np.flatnonzero(overlap > self.eps_star))
        sel = np.concatenate(sel) if sel else np.zeros(0, dtype=np.int64)
        ti, tj = g.tag[g.i[sel]], g.tag[g.j[sel]]
        member = in_group(self.members, ti) & in_group(self.members, tj)
        sel, ti, tj = sel[member], ti[member], tj[member]
        keys = self._keys(ti, tj)
        # the candidates in key order: the binary searches then walk
        # the bond list forwards (~3x faster); the bonds formed are np.unique's sorted keys anyway
        by_key = np.argsort(keys, kind="stable")   # (stable: a duplicate pair keeps its first values)
        sel, keys = sel[by_key], keys[by_key]
        bonded = self._bonded_keys()   # sorted: a binary search per candidate (np.isin sorts both, every window)
        at = np.minimum(np.searchsorted(bonded, keys), len(bonded) - 1)
        new = bonded[at] != keys if len(bonded) else np.ones(len(keys), dtype=bool)
        sel, keys = sel[new], keys[new]
        r_i, r_j = g.radius[g.i[sel]], g.radius[g.j[sel]]
        _, neck = pair_contact_area(r_i, r_j, g.distance[sel])
        found = (keys, neck, r_i + r_j)
        if g.comm.Get_size() > 1:   # the new bonds of every rank (a few per window, not the graph)
            parts = g.comm.allgather(found)
            found = tuple(np.concatenate([p[k] for p in parts]) for k in range(3))
        keys, first = np.unique(found[0], return_index=True)   # sorted, so every rank agrees
        if not len(keys):
            return 0
        self.tag_i = np.concatenate([self.tag_i, keys >> 32])
        self.tag_j = np.concatenate([self.tag_j, keys & 0xFFFFFFFF])
        self.area = np.concatenate([self.area, found[1][first]])
        self.radius_sum = np.concatenate([self.radius_sum, found[2][first]])
        self.formed += len(keys)
        self._hand_over()
        return len(keys)

    def commit_ruptures(self, comm) -> int:
        """Drop the bonds any rank saw rupture in the accepted window (collective).

        Parameters
        ----------
        comm : mpi4py.MPI.Comm
            The run's communicator (the rupture flags are OR-reduced over it).

        Returns
        -------
        int
            The number of bonds dropped.
        """
        broken = self.broken.astype(np.uint8)
        if comm.Get_size() > 1:
            comm.Allreduce(MPI.IN_PLACE, broken, op=MPI.LOR)
        keep = broken == 0
        n = int((~keep).sum())
        if n:
            self.tag_i, self.tag_j, self.area = self.tag_i[keep], self.tag_j[keep], self.area[keep]
            self.radius_sum = self.radius_sum[keep]
            self.ruptured += n
            self._hand_over()
        # (none ruptured on any rank: the C++ fix holds this list already and no rupture flag is
        # set, so handing it over again would only copy it and redo its atom-map look-up)
        return n

    @property
    def broken(self) -> np.ndarray:
        """Bonds this rank saw rupture in the current window (bool per bond of the list)."""
        return self._forces.broken() if self._forces is not None else np.zeros(self.count, dtype=bool)

    def _hand_over(self) -> None:
        """The bond list to the C++ fix (clears its rupture flags); every rank (collective)."""
        if self._forces is not None:
            self._forces.set(self.tag_i, self.tag_j, self.area, self.radius_sum)

    # ---- stages ----------------------------------------------------------------------------
    def attach(self, engine) -> None:
        """At the fix's line (fresh or resumed run): the C++ bond-force fix takes this place in
        LAMMPS's fix list, where the force callback used to be."""
        self.engine = engine
        if self._forces is None:
            factor = "stiffness" if self.soften_id is not None else None
            self._forces = BondForces(engine, f"{self.id}_bonds", self.stiffness, self.exponent, self.rupture,
                                      factor)
            self._hand_over()

    def declare(self, engine) -> None:
        self.attach(engine)

    def setup(self, ctx) -> None:
        self.prepare(ctx)
        self.form_bonds(ctx.graph)

    def prepare(self, ctx) -> None:
        """Group membership, the soften link and the ghost-cutoff check (collective). A run
        resumed from a checkpoint does not call setup(): the first before_mechanics does this.

        Parameters
        ----------
        ctx : coupler.api.Context
            The window context (its engine: box, groups, fields, ghost cutoff).
        """
        eng = ctx.engine
        self._read_box(eng)
        self.members = group_members_by_tag(eng, self.group)
        if self.soften_id is not None and "stiffness" not in eng.fields:
            raise self.error(f"soften {self.soften_id}: the stiffness field does not exist "
                             "(the sinter/soften line must come before this one)")
        self._check_ghost_cutoff(ctx)
        self.prepared = True

    def _read_box(self, eng) -> None:
        boxlo, boxhi, tilt, periodicity = eng.box()
        if any(abs(t) > 0.0 for t in tilt) and any(periodicity):
            raise self.error("bonds in a periodic triclinic box are not supported")

    def _check_ghost_cutoff(self, ctx) -> None:
        """Under MPI a bond's partner must be a ghost atom: the ghost cutoff must cover the
        longest bond, 2 R_max (1 + rupture). LAMMPS reports its cutoff with ``info``."""
        comm = ctx.comm
        if comm.Get_size() == 1:
            return
        local_max = float(ctx.engine.atoms("radius").max()) if ctx.engine.nlocal else 0.0
        longest_radius = comm.allreduce(local_max, op=MPI.MAX)
        if not math.isfinite(self.rupture):
            ctx.warn(f"fix {self.id} sinter/bond: rupture none: a bond stretched beyond the "
                                    "ghost cutoff stops the run (set comm_modify cutoff large enough)")
            return
        needed = 2.0 * longest_radius * (1.0 + self.rupture)
        cutoff = _ghost_cutoff(ctx.engine)
        if cutoff < needed:
            raise self.error(
                f"bonds up to 2 R_max (1 + rupture) = {needed:.6g} long must reach ghost atoms, but the ghost "
                f"cutoff is {cutoff:.6g}: add 'comm_modify cutoff {needed * 1.1:.4g}' (or larger) before this line")

    def before_mechanics(self, ctx) -> None:
        # the stagger re-runs the window's mechanics from its checkpoint after this hook only if
        # a mechanics input changed; the first force evaluation of such a run forgets the
        # ruptures of the previous iteration (if the run is skipped, LAMMPS keeps that
        # iteration's end state, ruptures included)
        self._forces.forget_at_next_force()
        if not self.prepared:
            self.prepare(ctx)

    def after_mechanics(self, ctx) -> None:
        lost = self._forces.lost_partners()
        lost = ctx.comm.allreduce(lost, op=MPI.SUM) if ctx.comm.Get_size() > 1 else lost
        if lost:
            raise self.error("bond partner(s) not found among the local and ghost atoms: a bond is "
                             "longer than the ghost cutoff (raise comm_modify cutoff, or set a rupture strain)")

    def repeats_at_same_positions(self, settings) -> bool:
        """``after_mechanics`` only checks that every bond partner was found."""
        return True

    def accept(self, ctx) -> None:
        self.commit_ruptures(ctx.comm)
        self.form_bonds(ctx.graph)

    def reject(self, ctx) -> None:
        self._forces.forget_now()

    def reads_temperature_iterate(self) -> bool:
        """Its hooks read the bond list, the positions and the stiffness factors, never
        ``d_temperature``."""
        return False

    def mechanics_inputs(self):
        """The committed bond list (constant inside a window), as its sorted pair keys."""
        return self._bonded_keys()

    # ---- output ------------------------------------------------------------------------------
    def values(self, ctx) -> dict:
        return {"bonds": self.count}

    def global_values(self, ctx) -> dict:
        return {"bonds": float(self.count), "bonds_formed": float(self.formed), "bonds_ruptured": float(self.ruptured)}

    def new_atoms(self, ctx, tags) -> None:
        """New particles have no bonds; group membership is read again (they may be in it)."""
        if getattr(self, "prepared", False):
            self.members = group_members_by_tag(ctx.engine, self.group)

    def summary(self) -> dict:
        return {"bonds": self.count, "bonds_formed": self.formed, "bonds_ruptured": self.ruptured}

    def state(self) -> dict:
        """The committed bond list and counters, JSON-serialisable (tags as ints, areas m^2)."""
        return {"tag_i": self.tag_i.tolist(), "tag_j": self.tag_j.tolist(), "area": self.area.tolist(),
                "radius_sum": self.radius_sum.tolist(), "formed": self.formed, "ruptured": self.ruptured}

    def load_state(self, state: dict) -> None:
        self.tag_i = np.asarray(state["tag_i"], dtype=np.int64)
        self.tag_j = np.asarray(state["tag_j"], dtype=np.int64)
        self.area = np.asarray(state["area"], dtype=float)
        self.radius_sum = np.asarray(state["radius_sum"], dtype=float)
        if not (len(self.tag_i) == len(self.tag_j) == len(self.area) == len(self.radius_sum)):
            raise ValueError("bond state: tag_i, tag_j, area and radius_sum differ in length")
        self.formed = int(state.get("formed", len(self.tag_i)))
        self.ruptured = int(state.get("ruptured", 0))
        self._hand_over()


def _ghost_cutoff(engine) -> float:
    """LAMMPS's ghost-atom cutoff (m) after set-up, from ``info communication`` (collective)."""
    path = engine.comm.bcast(f".sinter_info_comm.{os.getpid()}.txt", root=0)   # rank 0 writes it
    engine.command(f"info communication out overwrite {path}")
    value = None
    if engine.comm.Get_rank() == 0:
        try:
            with open(path) as handle:
                for line in handle:
                    if line.strip().startswith("Communication cutoff"):
                        value = float(line.split("=")[1].split()[0])
                        break
        finally:
            os.unlink(path)
    value = engine.comm.bcast(value, root=0)
    if value is None:
        raise RuntimeError("LAMMPS's info communication did not report a communication cutoff")
    return value
