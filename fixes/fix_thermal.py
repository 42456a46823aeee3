"""``fix ID group sinter/thermal``: particle temperatures by conduction and Joule heat.

Syntax (keywords in any order)::

    fix ID group sinter/thermal temperature T0 capacity C1 [C2 ...] conductivity K1 [K2 ...] &
        [law zohdi|radius] [wall WALL fixed T] [wall WALL conduct T Kwall] [solver cg|direct] &
        [preconditioner jacobi|ic0|mic0|dic|mdic]
    fix ID group sinter/thermal temperature T0 material NAME1 [NAME2 ...] [capacity ...] [conductivity ...] ...

``temperature``: initial temperature (K) of the fix group, one value or one per atom type, also of
atoms created later (fix pour, create_atoms); other atoms start at 0 K unless set
otherwise, e.g. ``set type 2 d_temperature 400`` after this line). ``capacity`` C (J/(kg K))
and ``conductivity`` K (W/(m K)) take one value per atom type (one value: all types).
``law zohdi`` (default, eq 33-34: K_ij A_ij / d_ij) or ``law radius`` (2 k a, LAMMPS's
``heat radius``). Walls: ``fixed T``: particles touching the wall take its temperature (the
paper's electrified walls, Fig. 5); ``conduct T Kwall``: heat flows through the wall contact
area to a wall held at T; walls not named are adiabatic. WALL is a wall fix with ``contacts``.

``material``: one material of the library (fixes/materials) per atom type (one: all types); its
tables give C(T) and k(T) (``capacity``/``conductivity`` numbers, if also given, override them as
constants).

Update (eq 36): m C (theta^{L+1} - theta^L)/dt = phi (Q+H)^{L+1} + (1-phi)(Q+H)^L, one sparse
SPD solve per iteration with the contacts at r^{L+1,K} (fixes.thermal.trapezoidal_step). With
temperature-dependent C(T) or k(T) (materials) the same rule in enthalpy, m (e(theta^{L+1}) -
e(theta^L)), e = int C dT, solved by Newton's method to 1e-13 of the heat moved
(fixes.enthalpy.enthalpy_step): heat content is conserved whatever C(T) does.
Per-atom field: d_temperature (K).
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass, field

import numpy as np

from coupler import api
from coupler.errors import ScriptError
from fixes import enthalpy, thermal
from fixes.base import SinterFix
from fixes.distributed import PRECONDITIONERS, row_sum
from fixes.geometry import wall_contact_area
from fixes.linalg import PatternCache, SolverSettings
from fixes.local_solves import heat_rate_at, nothing_to_solve, trapezoidal_step_local


@dataclass
class ThermalParams:
    """The keywords of ``fix ID group sinter/thermal`` (module docstring), with their defaults.

    Parameters
    ----------
    initial : list of float
        ``temperature`` T0 (K): one value, or one per atom type.
    capacity : list of float
        C per atom type (J/(kg K)).
    conductivity : list of float
        K per atom type (W/(m K)).
    law : {"zohdi", "radius"}
        Contact conductance law (eq 33-34 for zohdi).
    fixed_walls : list of (str, float)
        (wall fix ID, T in K).
    conduct_walls : list of (str, float, float)
        (wall fix ID, T in K, K_wall in W/(m K)).
    solver_method : {"cg", "direct"}
        Linear solver.
    preconditioner : {"jacobi", "ic0", "mic0", "dic", "mdic"}
        The distributed CG's preconditioner (solver cg; fixes/plugin/sinter_precond.h).
    materials : list of fixes.materials.Material, optional
        ``material``: one per atom type (one: all types); their tables give C(T) (J/(kg K)) and
        k(T) (W/(m K)).
    """

    initial: list | None = None
    capacity: list | None = None
    conductivity: list | None = None
    law: str = "zohdi"
    fixed_walls: list = field(default_factory=list)
    conduct_walls: list = field(default_factory=list)
    solver_method: str = "cg"
    preconditioner: str = "jacobi"
    materials: list | None = None

    def validate(self, kw) -> None:
        """Required keywords present (raise through ``kw.error``)."""
        for name in ("initial", "capacity", "conductivity"):
            if getattr(self, name) is None and not (self.materials and name != "initial"):
                raise kw.error(f"missing keyword {'temperature' if name == 'initial' else name}")


class ThermalFix(SinterFix):
    style = "thermal"
    Params = ThermalParams
    provides = ("conduction",)
    fields = ("temperature",)
    uses = ("joule", "supply")   # the Joule heat of sinter/electric (after sinter/supply set it), when present
    mask = api.SETUP | api.BEGIN_RUN | api.AFTER_MECHANICS | api.ACCEPT | api.REJECT | api.MAX_WINDOW
    columns = (api.Column("theta_min", unit="K"), api.Column("theta_mean", "{:>10.5g}", unit="K"),
               api.Column("theta_max", "{:>10.5g}", unit="K"))
    converge = (api.Converged("temperature", "theta", label="err_th"),)
    post_fields = (api.PostField("temperature", "K", "temperature θ"),)
    outputs = (api.Output("thermal_solves"), api.Output("heat_in", "J"), api.Output("energy_residual"))
    global_vector = (
        api.Global("theta_mean", "K", "mean particle temperature"),
        api.Global("theta_min", "K", "lowest particle temperature"),
        api.Global("theta_max", "K", "highest particle temperature"),
        api.Global("heat_in", "J", "heat delivered since the start (Joule heat + conducting walls, eq 36)"),
        api.Global("heat_gained", "J", "heat content gained since the start, sum m (e(theta) - e(theta_0))"),
        api.Global("energy_residual", "", "|heat gained - heat in| / heat in (0 with fixed walls: not metered)"),
    )
    hint = "fix ID all sinter/thermal ..."
    needs_plugin = True     # the distributed solve's ghost exchange is the plugin's fix SINTER/COMM
    #: (keyword, argument, physical dimension) of every number it reads (coupler/units.py)
    keyword_units = (("temperature", "T0", "temperature"), ("capacity", "C", "specific heat capacity"),
                     ("conductivity", "K", "thermal conductivity"), ("wall fixed", "T", "temperature"),
                     ("wall conduct", "T", "temperature"), ("wall conduct", "Kwall", "thermal conductivity"))

    def parse(self, kw) -> None:
        p = self.params
        while kw.more():
            word = kw.keyword()
            if word == "temperature":
                p.initial = kw.floats("temperature", 0.0)
            elif word in ("capacity", "conductivity"):
                setattr(p, word, kw.floats(word, 0.0, low_open=word == "capacity"))
            elif word == "law":
                p.law = kw.choice("law", thermal.CONDUCTANCE_LAWS)
            elif word == "material":
                from fixes.materials import MaterialError, is_material_word, load

                names = [kw.next_word("material name")]
                while kw.more() and is_material_word(kw.peek()):
                    names.append(kw.next_word("material name"))
                try:
                    p.materials = [load(name).in_units(kw.units) for name in names]
                except MaterialError as err:
                    raise kw.error(str(err)) from None
                try:
                    self.tables = self._tables(p)
                except Exception as err:   # a material without one of the two tables
                    raise kw.error(str(err)) from None
            elif word == "wall":
                wall = kw.next_word("wall fix ID")
                kind = kw.choice("wall condition", ("fixed", "conduct"))
                if kind == "fixed":
                    p.fixed_walls.append((wall, kw.float("wall temperature", 0.0)))
                else:
                    p.conduct_walls.append((wall, kw.float("wall temperature", 0.0),
                                            kw.float("wall conductivity", 0.0)))
            elif word == "solver":
                p.solver_method = kw.choice("solver", ("cg", "direct"))
            elif word == "preconditioner":
                p.preconditioner = kw.choice("preconditioner", PRECONDITIONERS)
            else:
                raise kw.unknown(word)

    @staticmethod
    def _tables(p):
        """(C(T), k(T)) per type from the materials; numbers given override as constants."""
        def per_type(prop, numbers):
            if numbers is not None:
                return enthalpy.PerType(tuple(enthalpy.TemperatureTable((300.0,), (v,)) for v in numbers))
            return enthalpy.PerType(tuple(enthalpy.TemperatureTable(*map(tuple, m.table(prop))) for m in p.materials))
        return per_type("heat_capacity", p.capacity), per_type("thermal_conductivity", p.conductivity)

    def init(self) -> None:
        # C(T), k(T) per type when a material makes them temperature dependent (None: constants);
        # built again here: capacity/conductivity numbers may follow the material keyword
        self.tables = self._tables(self.params) if self.params.materials else None
        self.solver = SolverSettings(method=self.solver_method)
        self.patterns = PatternCache()   # the sparsity pattern of the last graph's system
        # default Jacobi: the capacity term m C / dt dominates the heat system's diagonal, so 2-4
        # iterations converge and a factor's set-up would cost more than it saves
        self.preconditioner = self.params.preconditioner
        self.iterations = 0              # CG iterations of all distributed solves so far
        self.theta_accepted = None    # by tag: theta^L
        self.rate_accepted = None     # by tag: (Q+H)^L (W)
        # tags whose rows of theta/rate_accepted are this rank's up-to-date ones (its own atoms
        # at the last accept: the distributed path writes only those); None: every row is
        self.owned = None
        self.trial = None
        self._trial_graph = None   # weakref to the local graph of the trial's tags
        self._fresh = None         # (weakref to a graph, owned) whose _refresh is done
        # the last compiled heat step's operator and answer, reused by the re-solve at the accepted
        # state (fixes/local_solves.py trapezoidal_step_local); emptied at every accept and reject
        self.heat_memo = {}
        self.skipped_note = False
        self.solves = 0
        self.heat_in = 0.0            # J delivered by Joule heat and conductive walls (trapezoid)

    @property
    def walls(self) -> tuple[str, ...]:
        return tuple(w for w, _ in self.fixed_walls) + tuple(w for w, _, _ in self.conduct_walls)

    def check(self, scene) -> None:
        for wall in self.walls:
            if wall not in scene.wall_fixes:
                raise self.error(f"wall {wall} is not a wall fix of this script")
            _, cmd, words = scene.wall_fixes[wall]
            if "contacts" not in words:
                raise ScriptError(f"fix {wall} is a thermal wall of fix {self.id} sinter/thermal: "
                                  "give it the keyword 'contacts'", cmd.where)

    def declare(self, engine) -> None:
        self.start_at_t0(engine, np.ones(engine.nlocal, dtype=bool))

    def start_at_t0(self, engine, which) -> None:
        """The local atoms ``which`` of the fix group take T0 (of their type); collective.

        Parameters
        ----------
        engine : coupler.engine.Engine
            The LAMMPS gate; its ``d_temperature`` field is written (K in si).
        which : numpy.ndarray of bool
            One flag per local atom: True for the atoms that start at T0 (new or all).
        """
        t0 = np.asarray(self.initial, dtype=float)
        types = engine.atoms("type")
        values = np.full(len(types), t0[0]) if len(t0) == 1 else t0[np.clip(types - 1, 0, len(t0) - 1)]
        chosen = which & engine.group_mask(self.group)
        engine.field("temperature")[chosen] = values[chosen]

    # ---- coefficients --------------------------------------------------------------------
    def per_type(self, values, graph, what) -> np.ndarray:
        """One coefficient per particle from a per-atom-type table.

        Parameters
        ----------
        values : sequence of float
            One value per atom type, or one value for all types (unit of the coefficient).
        graph : coupler.graph.ContactGraph
            The particles (their types).
        what : str
            The keyword's name, for the error message.

        Returns
        -------
        numpy.ndarray, shape (n,)
            The value of each particle's type.

        Raises
        ------
        coupler.errors.ScriptError
            The box has an atom type the table has no value for.
        """
        table = np.asarray(values, dtype=float)
        if len(table) == 1:
            return np.full(graph.n, table[0])
        if graph.n and graph.type.max() > len(table):
            raise self.error(f"{what} has {len(table)} values but the box has atom type {graph.type.max()}")
        return table[graph.type - 1]

    def heat_capacity(self, g, theta=None) -> np.ndarray:
        """m_i C_i (J/K) per particle (at temperatures theta when C depends on T).

        Parameters
        ----------
        g : coupler.graph.ContactGraph
            The particles (mass in kg, type).
        theta : array_like, shape (n,), optional
            Temperatures (K), needed when C depends on T (materials).

        Returns
        -------
        numpy.ndarray, shape (n,)
            m_i C_i (J/K).
        """
        if self.tables is None:   # constant C: once per graph (the step and the window cap)
            cached = getattr(self, "_capacity_of", None)
            if cached is not None and cached[0]() is g:
                return cached[1]
            values = g.mass * self.per_type(self.capacity, g, "capacity")

            def forget(ref, fix=weakref.ref(self)):   # not kept beyond its graph (the memory bench's peak)
                owner = fix()
                if owner is not None and getattr(owner, "_capacity_of", (None,))[0] is ref:
                    owner._capacity_of = None

            self._capacity_of = (weakref.ref(g, forget), values)
            return values
        self._check_types(g)
        return g.mass * self.tables[0](g.type, theta)

    def _check_types(self, g) -> None:
        if len(self.tables[0].tables) > 1 and g.n and g.type.max() > len(self.tables[0].tables):
            raise self.error(f"material has {len(self.tables[0].tables)} names but the box has atom type {g.type.max()}")

    def network(self, g, theta=None):
        """Conduction network (eq 33-34) and the Dirichlet particles at the graph's positions
        (conductivities at temperatures theta when k depends on T).

        Parameters
        ----------
        g : coupler.graph.ContactGraph
            Contacts, radii (m) and wall contacts at the current positions.
        theta : array_like, shape (n,), optional
            Temperatures (K), needed when k depends on T (materials).

        Returns
        -------
        network : fixes.thermal.ThermalNetwork
            Contact conductances G_ij (W/K) and the conducting walls.
        held : numpy.ndarray of int
            Particles touching a ``fixed`` wall.
        held_temperature : numpy.ndarray
            Their wall's temperature (K).
        """
        cached = getattr(self, "_network_of", None)
        if self.tables is None and cached is not None and cached[0]() is g:
            return cached[1]   # constant k: one network per graph (step, accept, cap)
        if self.tables is None:
            k = self.per_type(self.conductivity, g, "conductivity")
        else:
            self._check_types(g)
            k = self.tables[1](g.type, theta)
        a, _ = g.pair_geometry()   # shared with sinter/electric: once per graph
        if hasattr(g, "exchange"):   # a rank-local graph: the plugin's compiled law, one pass
            G = g.exchange.pair_conductance(self.law, g.i, g.j, k, a, g.distance)
        else:
            G = thermal.pair_conductance(self.law, k[g.i], k[g.j], a, g.distance)
        wall_p, wall_g, wall_t = [], [], []
        for wall, t_wall, k_wall in self.conduct_walls:
            touch = g.walls[wall]
            a_w, _ = wall_contact_area(g.radius[touch.index], touch.overlap)
            wall_p.append(touch.index)
            wall_g.append(thermal.wall_conductance(self.law, k[touch.index], k_wall, a_w, g.radius[touch.index]))
            wall_t.append(np.full(len(touch.index), t_wall))
        net = thermal.ThermalNetwork(
            g.i, g.j, G,
            wall_particles=np.concatenate(wall_p) if wall_p else np.zeros(0, dtype=np.int64),
            wall_conductance=np.concatenate(wall_g) if wall_g else np.zeros(0),
            wall_temperature=np.concatenate(wall_t) if wall_t else 0.0)
        held = [g.walls[w].index for w, _ in self.fixed_walls]
        held_t = [np.full(len(g.walls[w].index), t) for w, t in self.fixed_walls]
        held = np.concatenate(held) if held else np.zeros(0, dtype=np.int64)
        held_t = np.concatenate(held_t) if held_t else np.zeros(0)
        if self.tables is None:
            self._remember_network(g, (net, held, held_t))
        return net, held, held_t

    def _remember_network(self, g, network) -> None:
        """Keep ``network`` for graph ``g`` without keeping ``g``: a weak reference, and the
        network goes when the graph does (else the last graph's contact arrays and conductances,
        ~40 B per contact, stay resident while the next graph is read: the memory bench's peak)."""
        def forget(ref, fix=weakref.ref(self)):
            owner = fix()
            if owner is not None and getattr(owner, "_network_of", (None,))[0] is ref:
                owner._network_of = None

        self._network_of = (weakref.ref(g, forget), network)

    def joule(self, ctx, g) -> np.ndarray:
        """Joule heat per particle (W, eq 35) from sinter/electric's field, zeros without it.

        Parameters
        ----------
        ctx : coupler.api.Context
            The coupling context (its engine holds the fields).
        g : coupler.graph.ContactGraph
            The graph to collect the field on.

        Returns
        -------
        numpy.ndarray, shape (n,)
            H_i (W), a copy.
        """
        if "joule" in ctx.engine.fields:   # a copy: on one rank collect() is LAMMPS's own array
            return np.array(g.collect(ctx.engine.field("joule")))
        return np.zeros(g.n)

    # ---- stages ----------------------------------------------------------------------------
    def setup(self, ctx) -> None:
        if self.distributed:
            return self._setup_local(ctx, ctx.graph.local)
        g = ctx.graph
        theta = g.collect(ctx.engine.field("temperature")).copy()
        net, held, held_t = self.network(g, theta)
        theta[held] = held_t   # particles already touching a fixed wall take its temperature
        if self.tables is not None:
            net, _, _ = self.network(g, theta)
        ctx.engine.field("temperature")[...] = theta[g.own]
        self.rate_accepted = _by_tag(g.tag, thermal.heat_rate(theta, net, self.joule(ctx, g)))
        self.theta_accepted = _by_tag(g.tag, theta)
        self.capacity_by_tag = _by_tag(g.tag, self.heat_capacity(g, theta))
        self.mass_by_tag = _by_tag(g.tag, g.mass)
        self.type_by_tag = _by_tag(g.tag, g.type).astype(np.int64)
        self.theta_initial = self.theta_accepted.copy()
        self.owned = None
        self.comm = ctx.comm
        self.power_accepted = float(np.sum(self.joule(ctx, g) + net.wall_power(theta)))

    def _setup_local(self, ctx, g) -> None:
        """setup() on own rows: the network and the heat rate from this rank's contacts (no
        gathered contact graph: at 5e4 spheres the global view and its network were a 28 MiB
        peak); only the per-atom results are gathered into the tag-indexed arrays (collective)."""
        eng = ctx.engine
        theta = np.array(eng.field("temperature"))
        net, held, held_t = self.network(g)
        theta[held] = held_t   # particles already touching a fixed wall take its temperature
        eng.field("temperature")[...] = theta
        heat = _own_joule(eng, g)
        rate, walls = heat_rate_at(g, net, theta, heat)
        own = g.own
        tags = g.gather(g.tag[own])

        def by_tag(values):
            return _by_tag(tags, g.gather(values))

        self.rate_accepted, self.theta_accepted = by_tag(rate), by_tag(theta)
        self.capacity_by_tag = by_tag(self.heat_capacity(g)[own])
        self.mass_by_tag = by_tag(g.mass[own])
        self.type_by_tag = by_tag(g.type[own]).astype(np.int64)
        self.theta_initial = self.theta_accepted.copy()
        self.owned = None
        self.comm = ctx.comm
        (power,) = g.allsum([np.sum(heat) + np.sum(walls)])
        self.power_accepted = float(power)

    def begin_run(self, ctx) -> None:
        """Temperatures set by script commands between runs become the accepted state (and
        the heat rate (Q+H)^L is recomputed from them)."""
        g = ctx.graph
        self.share_state(ctx.comm)
        theta = g.collect(ctx.engine.field("temperature"))
        if self.theta_accepted is None or np.array_equal(theta, self.theta_accepted[g.tag]):
            return
        net, _, _ = self.network(g, theta)
        heat = self.joule(ctx, g)
        self.theta_accepted[g.tag] = theta
        self.rate_accepted[g.tag] = thermal.heat_rate(theta, net, heat)
        self.power_accepted = float(np.sum(heat + net.wall_power(theta)))

    def after_mechanics(self, ctx) -> None:
        if self._trial_unread(ctx):
            self.trial = None   # eq 36 is solved once, at the accept, with the accepted Joule heat
            return
        self._step(ctx, ctx.graph)

    def _trial_unread(self, ctx) -> bool:
        """Whether this iteration's theta^{L+1,K} would be replaced before anything reads it: the
        window is accepted at its first iteration whatever its fields (an implicit scheme and
        no fix feeds the mechanics: coupler/coupling/loop.py sets that iteration's w to 0, so
        Lambda and coupling.csv do not see theta), and no hook called between this
        ``after_mechanics`` and this ``accept`` reads d_temperature (``reads_temperature_iterate``:
        the after_mechanics of the fixes after this one, the accept of those before it, e.g.
        sinter/electric when sigma depends on theta, a pid supply's sensor). The accept then
        solves eq 36 with the Joule heat of the accepted state, as it re-solves a trial whose
        Joule heat changed (``current accepted``) and keeps a trial whose Joule heat did not:
        both give what the one solve at the accept gives (the same inputs, the same bits), one
        solve per window fewer. The same answer on every rank (settings and fix types only)."""
        fixes = ctx.fixes
        if not (self.distributed and ctx.iteration == 1 and getattr(ctx.settings, "implicit", False)
                and self in fixes) or any(fx.feeds_mechanics for fx in fixes):
            return False
        me = fixes.index(self)
        return not any(fx.reads_temperature_iterate() for n, fx in enumerate(fixes)
                       if (n > me and fx.has(api.AFTER_MECHANICS)) or (n < me and fx.has(api.ACCEPT)))

    @property
    def distributed(self) -> bool:
        """Eq 36 on own rows (solver cg, constant C, k); else the global view on every rank."""
        return self.tables is None and self.solver_method == "cg"

    def _step(self, ctx, graph, rate: bool = False) -> None:
        """theta^{L+1} by eq 36 at the positions r^{L+1,K} of ``graph`` with the Joule heat the
        d_joule field holds now; written to d_temperature, kept as the trial. Distributed: on
        this rank's own rows (graph.local), its (Q+H)^{L+1} left to the accept unless ``rate``
        (a trial's rate is wanted only if it is accepted as it is); else on the global view."""
        eng, local = ctx.engine, self.distributed
        g = graph.local if local else graph
        own = g.own
        tags = g.tag[own] if local else g.tag
        if local:
            self._refresh(ctx.comm, tags, g)   # atoms that changed rank since the last accept
        theta_now = self.theta_accepted[tags]
        rate_now = self.rate_accepted[tags]
        heat = _own_joule(eng, g) if local else self.joule(ctx, g)
        net, held, held_t = self.network(g, None if local else theta_now)
        if local:   # the nothing-to-solve test inside the step: its reduction joins the step's own
            step = trapezoidal_step_local(g, theta_now, self.heat_capacity(g)[own], ctx.dt, net, heat, rate_now,
                                          phi=ctx.phi, held=held, held_temperature=held_t,
                                          preconditioner=self.preconditioner, patterns=self.patterns,
                                          memo=self.heat_memo, rate=rate, skip_when_nothing=True)
            nothing = step is None
        else:
            nothing = nothing_to_solve(theta_now, rate_now, heat, net, held_t)
        if nothing:
            if not self.skipped_note:
                ctx.note(f"sinter: fix {self.id}: uniform temperature, no heat source, no wall "
                         "contact: conduction solve skipped until that changes")
                self.skipped_note = True
            self.trial = (tags, theta_now, rate_now, heat)
            self._trial_graph = weakref.ref(g)
            eng.field("temperature")[...] = theta_now if local else theta_now[own]
            return
        self.skipped_note = False
        if not local and self.tables is None:   # (distributed: solved above, with the test)
            step = thermal.trapezoidal_step(
                theta_now, self.heat_capacity(g), ctx.dt, net, heat, rate_now,
                phi=ctx.phi, dirichlet_particles=held, dirichlet_temperature=held_t, solver=self.solver,
                patterns=self.patterns)
        elif not local:
            try:
                step = enthalpy.enthalpy_step(
                    theta_now, g.mass, g.type, self.tables[0], ctx.dt, lambda theta: self.network(g, theta)[0],
                    heat, rate_now, phi=ctx.phi, dirichlet_particles=held, dirichlet_temperature=held_t,
                    solver=self.solver)
            except RuntimeError as err:
                from coupler.errors import NumericalFailure

                raise NumericalFailure(f"fix {self.id} sinter/thermal: {err}") from None
        self.trial = (tags, step.theta, step.rate, heat)
        self._trial_graph = weakref.ref(g)   # whose own atoms ``tags`` are (the accept's refresh memo)
        eng.field("temperature")[...] = step.theta if local else step.theta[own]
        self.iterations += step.iterations
        self.solves += 1

    def repeats_at_same_positions(self, settings) -> bool:
        """Eq 36 starts from the accepted state theta^L (and its Joule heat, the d_joule the fixes
        before it wrote), never from the latest iterate, and its solve starts from the explicit
        predictor: the same positions give bitwise the same theta^{L+1,K}."""
        return True

    def accept(self, ctx) -> None:
        if self.distributed:
            return self._accept_local(ctx, ctx.graph.local)
        g = ctx.graph   # the accepted state's
        heat = self.joule(ctx, g)
        if not np.array_equal(heat, self.trial[3]):
            # ``current accepted`` (the paper's): sinter/electric has just re-solved the current at
            # the accepted positions, so the Joule heat of the state L+1 differs from the one the
            # iterations used. Eq 36 is re-solved with it (same contacts), so that theta^{L+1} and
            # the stored (Q+H)^{L+1} belong to the current dumped with this state.
            self._step(ctx, g)
        tags, _, rate, _ = self.trial
        # the stagger may have relaxed (Aitken) the last iterate: the field is the truth
        theta = g.collect(ctx.engine.field("temperature"))
        self.theta_accepted[tags] = theta
        self.rate_accepted[tags] = rate
        # The heat input is metered from the accepted state as written out (d_joule, wall
        # contacts at these positions and temperatures), independent of the trial bookkeeping.
        power = float(np.sum(heat))
        if self.conduct_walls:
            power += float(np.sum(self.network(g, theta)[0].wall_power(theta)))
        self.heat_in += thermal.trapezoid_heat(ctx.dt, ctx.phi, self.power_accepted, power)
        self.power_accepted = power
        self.trial = None

    def _accept_local(self, ctx, g) -> None:
        """accept() on own rows: each rank updates the rows of its own atoms (see _refresh)."""
        eng = ctx.engine
        heat = _own_joule(eng, g)
        # no trial (_trial_unread: on every rank), or ``current accepted`` changed its Joule heat
        if self.trial is None or g.allmax(float(not np.array_equal(heat, self.trial[3]))) > 0.0:
            self._step(ctx, ctx.graph, rate=True)   # ``current accepted``: see accept()
        tags, theta_trial, rate, heat_trial = self.trial
        if rate is None:   # the trial's (Q+H)^{L+1}, left out by its step (the same bits)
            rate, _ = heat_rate_at(g, self.network(g)[0], theta_trial, heat_trial)
        theta = np.array(eng.field("temperature"))   # the stagger may have relaxed the iterate
        # this rank's rows only (no gather: nothing proportional to the atom count per window)
        self.theta_accepted[tags], self.rate_accepted[tags] = theta, rate
        self.owned = np.sort(tags)
        # every rank's rows are now its atoms in the trial's graph: a refresh for that graph would
        # move nothing on any rank (the ranks' graphs are built together, so all skip it alike)
        self._fresh = (self._trial_graph, self.owned)
        self.comm = ctx.comm
        power = np.sum(heat)
        if self.conduct_walls:
            power += np.sum(self.network(g)[0].wall_power(theta))
        (power,) = g.allsum([power])
        self.heat_in += thermal.trapezoid_heat(ctx.dt, ctx.phi, self.power_accepted, float(power))
        self.power_accepted = float(power)
        self.trial = None
        self.heat_memo.clear()   # the next window starts from another state

    def reject(self, ctx) -> None:
        self.trial = None
        self.heat_memo.clear()

    def max_window(self, ctx) -> float:
        """Eq 36 is monotone (no temperature overshoots its neighbours' or walls' range) when its
        explicit part is: (1 - phi) dt sum_j G_ij <= m_i C_i on the accepted contacts (the
        implicit part is an M-matrix for any dt). Longer windows make a contact whose time
        constant m C / G is shorter than the window oscillate (tests/test_hard_cases.py, 07b)."""
        graph, phi = ctx.last_graph, ctx.phi
        if graph is None or self.theta_accepted is None or phi >= 1.0:
            return float("inf")
        g = graph.local
        own = g.own
        # per slot: k(T), C(T) of ghosts too (constant C, k: not needed, the rows may be stale)
        theta = self.theta_accepted[g.tag] if self.tables is not None else None
        net, held, _ = self.network(g, theta)
        degree = row_sum(g, net.conductance) + np.bincount(net.wall_particles, weights=net.wall_conductance,
                                                           minlength=g.nlocal)
        capacity = self.heat_capacity(g, theta)[own]
        free = degree > 0.0
        free[held] = False
        local_min = float(np.min(capacity[free] / degree[free])) if free.any() else float("inf")
        shortest = -g.allmax(-local_min)
        return shortest / (1.0 - phi) if np.isfinite(shortest) else float("inf")

    # ---- output ------------------------------------------------------------------------------
    def values(self, ctx) -> dict:
        g = ctx.last_graph.local
        self._refresh(ctx.comm, g.tag[g.own], g)
        theta = self.theta_accepted[g.tag[g.own]]
        total, count = g.allsum([theta.sum(), len(theta)])
        if count == 0:   # an empty box (atoms still to come: fix pour)
            return dict.fromkeys(("theta_min", "theta_mean", "theta_max"), float("nan"))
        hi, neg_lo = g.allmax([theta.max(initial=-np.inf), -theta.min(initial=np.inf)])
        return {"theta_min": float(-neg_lo), "theta_mean": float(total / count), "theta_max": float(hi)}

    def global_values(self, ctx) -> dict:
        out = self.values(ctx) if ctx.last_graph is not None else {}
        out["heat_in"] = self.heat_in
        if self.theta_accepted is not None:
            if self.tables is not None:
                out["heat_gained"] = self.heat_content_balance()[0]
            else:
                out["heat_gained"] = self._balance_sums(ctx.comm)[0]
        out["energy_residual"] = self.energy_residual(ctx.comm)
        return out

    def new_atoms(self, ctx, tags) -> None:
        """New particles of the fix group start at T0 of their type (the others at 0 K, as at the
        fix's line); their heat content counts from their entry."""
        eng, g = ctx.engine, ctx.graph
        self.share_state(ctx.comm)
        self.start_at_t0(eng, np.isin(eng.tags(), tags))
        if self.theta_accepted is None:   # before the first coupled window: setup() sees them
            return
        size = int(g.tag.max()) + 1 if g.n else 1
        for name in ("theta_accepted", "rate_accepted", "capacity_by_tag", "theta_initial", "mass_by_tag", "type_by_tag"):
            old = getattr(self, name)
            setattr(self, name, np.concatenate([old, np.zeros(max(0, size - len(old)), dtype=old.dtype)]))
        theta = np.array(g.collect(eng.field("temperature")), dtype=float)
        new = np.isin(g.tag, tags)
        for name, values in (("theta_accepted", theta), ("theta_initial", theta), ("mass_by_tag", g.mass),
                             ("capacity_by_tag", self.heat_capacity(g, theta)), ("type_by_tag", g.type)):
            getattr(self, name)[g.tag[new]] = values[new]
        net, _, _ = self.network(g, self.theta_accepted[g.tag])
        rate = thermal.heat_rate(self.theta_accepted[g.tag], net, self.joule(ctx, g))
        self.rate_accepted[g.tag[new]] = rate[new]

    _STATE = ("theta_accepted", "rate_accepted", "capacity_by_tag", "theta_initial", "heat_in",
              "power_accepted", "solves", "mass_by_tag", "type_by_tag")

    def _refresh(self, comm, tags, graph=None) -> None:
        """Rows of ``tags`` (this rank's atoms now, the own atoms of ``graph``) up to date: the
        accepted values of atoms that changed rank since the last accept come from the rank that
        owned them then; only those atoms are exchanged (collective). O(own atoms): membership by
        two per-tag flags, no sort or set operation over the rank's atoms (np.setdiff1d/union1d
        were ~2 ms per call at 1e4 own atoms, 4-5 calls per window). Done once per graph: again
        for the same graph (the accept's re-solve, the accepted outputs) it would move nothing,
        so it is skipped, on every rank alike (the ranks build their graphs together): 2 exchanges
        a window of two passes instead of 5."""
        if self.owned is None or comm.Get_size() == 1:
            return   # one rank: no atom changes rank, and the exchange below would change nothing
        fresh = self._fresh
        if graph is not None and fresh is not None and fresh[0]() is graph and fresh[1] is self.owned:
            return
        self._refresh_exchange(comm, tags)
        self._fresh = (weakref.ref(graph), self.owned) if graph is not None else None

    def _refresh_exchange(self, comm, tags) -> None:
        """_refresh's exchange (collective)."""
        mine = self._owned_flags()
        arrived = tags[~mine[tags]]
        here = self._scratch_flags
        here[tags] = True
        departed = self.owned[~here[self.owned]]
        here[tags] = False
        offered = (departed, self.theta_accepted[departed], self.rate_accepted[departed])
        parts = comm.allgather(offered)
        got = [np.concatenate([p[k] for p in parts]) for k in range(3)]
        take = np.isin(got[0], arrived)
        if not take.any():
            return
        new = got[0][take]
        self.theta_accepted[new] = got[1][take]
        self.rate_accepted[new] = got[2][take]
        new = np.sort(new)
        self.owned = np.insert(self.owned, np.searchsorted(self.owned, new), new)   # stays sorted
        mine[new] = True
        self._flags_of = self.owned

    def _owned_flags(self) -> np.ndarray:
        """Per tag, whether its row is in ``self.owned`` (kept in step with it: rebuilt only
        when ``owned`` was replaced, clearing the former rows, not the whole array)."""
        size = len(self.theta_accepted)
        flags = getattr(self, "_flags", None)
        if flags is None or len(flags) != size:
            flags = self._flags = np.zeros(size, dtype=bool)
            self._scratch_flags = np.zeros(size, dtype=bool)
            self._flags_of = None
        if self._flags_of is not self.owned:
            if self._flags_of is not None:
                flags[self._flags_of] = False
            flags[self.owned] = True
            self._flags_of = self.owned
        return flags

    def share_state(self, comm) -> None:
        """Every rank's up-to-date rows into every rank's tag-indexed arrays, so that they hold
        the whole accepted state (before ``state()``, a script's change of the temperatures,
        new atoms; collective, O(N): not in the windows' path).

        Parameters
        ----------
        comm : mpi4py.MPI.Comm
        """
        if self.owned is None:
            return
        offered = (self.owned, self.theta_accepted[self.owned], self.rate_accepted[self.owned])
        parts = comm.allgather(offered) if comm.Get_size() > 1 else [offered]
        for tags, theta, rate in parts:
            self.theta_accepted[tags], self.rate_accepted[tags] = theta, rate
        self.owned = None

    def _balance_sums(self, comm) -> tuple[float, float]:
        """sum m C (theta - theta0) (J) and sum |m C (theta - theta0)| over every particle: over
        this rank's up-to-date rows and reduced, or over the whole arrays when every row is."""
        rows = slice(None) if self.owned is None else self.owned
        change = self.capacity_by_tag[rows] * (self.theta_accepted[rows] - self.theta_initial[rows])
        sums = np.array([np.sum(change), np.sum(np.abs(change))])
        if self.owned is not None and comm.Get_size() > 1:
            from mpi4py import MPI

            comm.Allreduce(MPI.IN_PLACE, sums, op=MPI.SUM)
        return float(sums[0]), float(sums[1])

    def state(self) -> dict:
        # before the first coupled window (setup) some of these do not exist yet: None
        # (collective callers run share_state first: coupler/restart.py)
        return {name: getattr(self, name, None) for name in self._STATE}

    def load_state(self, state: dict) -> None:
        for name in self._STATE:
            if name in state:   # mass/type by tag: absent in states written before them
                setattr(self, name, state[name])
        self.owned = None

    def energy_residual(self, comm=None) -> float:
        """|sum m C (theta - theta0) - heat in| / heat in: exact for the trapezoidal rule (eq 36) when no
        fixed-temperature wall exchanges heat (their heat flow is not metered); else NaN. Collective
        while the rows are rank-local (the distributed path between accepts).

        Parameters
        ----------
        comm : mpi4py.MPI.Comm, optional
            Default: the communicator of the last accepted window.

        Returns
        -------
        float
            The relative energy mismatch of the accepted state (dimensionless), NaN with fixed walls
            or before the first accepted state.
        """
        if self.fixed_walls or self.theta_accepted is None:
            return float("nan")
        if self.tables is not None:
            return self.heat_content_balance()[1]
        stored, moved = self._balance_sums(comm if comm is not None else self.comm)
        # thermal.energy_balance's mismatch, from the reduced sums
        return abs(stored - self.heat_in) / max(abs(self.heat_in), moved, np.finfo(float).tiny)

    def heat_content_balance(self) -> tuple[float, float]:
        """Enthalpy gained since the start and its relative mismatch with the heat input.

        Returns
        -------
        gained : float
            sum_i m_i (e_i(theta_i) - e_i(theta_i(0))) (J), e = int C dT of each particle's material.
        mismatch : float
            |gained - heat in| / scale (dimensionless), scale the larger of |heat in| and
            sum_i |m_i (e_i(theta_i) - e_i(theta_i(0)))|.
        """
        have = self.mass_by_tag > 0
        gained = self.mass_by_tag[have] * (self.tables[0].integral(self.type_by_tag[have], self.theta_accepted[have])
                                           - self.tables[0].integral(self.type_by_tag[have], self.theta_initial[have]))
        stored = float(np.sum(gained))
        scale = max(abs(self.heat_in), float(np.sum(np.abs(gained))), np.finfo(float).tiny)
        return stored, abs(stored - self.heat_in) / scale

    def summary(self) -> dict:
        return {"thermal_solves": self.solves, "heat_in": self.heat_in,
                "energy_residual": self.energy_residual()}


def _by_tag(tags, values) -> np.ndarray:
    out = np.zeros(int(tags.max()) + 1 if len(tags) else 1)
    out[tags] = values
    return out


def _own_joule(eng, g) -> np.ndarray:   # this rank's Joule heat (W, eq 35), a copy; 0 without it
    return np.array(eng.field("joule")) if "joule" in eng.fields else np.zeros(g.nlocal)
