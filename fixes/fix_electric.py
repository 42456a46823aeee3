"""``fix ID group sinter/electric``: the current through the contacts and its Joule heat.

Syntax (keywords in any order)::

    fix ID group sinter/electric model zohdi electrode WALL J [electrode WALL J ...] &
        sigma S1 [S2 ...] absorption a [solver cg|direct|sweep] [sigma_law LAW ...]
    fix ID group sinter/electric model kirchhoff anode WALL cathode WALL current I|voltage V &
        sigma S1 [S2 ...] [absorption a] [solver cg|direct] [film RF]
    (either model) [preconditioner jacobi|ic0|mic0|dic|mdic] [rtol auto|R]

WALL is the ID of a ``fix wall/gran``, ``wall/gran/region`` or ``wall/gran/soften`` of the
script, given the ``contacts`` keyword (that is how the particles touching it are known).
``circuit closed`` (default): current flows only in clusters that touch two electrodes (a
closed circuit); ``circuit any``: eq 42 as printed, one electrode electrifies its cluster.
``sigma`` takes one electrical conductivity (S/m) per atom type (one value: all types);
``material NAME [NAME ...]`` instead (one per atom type, or one for all; fixes/materials):
sigma_i(theta) = 1 / rho_e(theta) of the type's material, its resistivity table (linear in
between, constant beyond the ends; 300 K before a temperature field exists).
``sigma_law constant`` (default) | ``sigmoid theta_ref K1 gamma1`` (eq 50) |
``table T1 F1 T2 F2 ...`` (factor F of sigma at temperature T, linear in between).

zohdi (the paper, eq 42): J_i = sum_j J_j A_ij / sum_j A_ij, particles touching an electrode
take its J; Joule heat eq 35, H_i = a J_i^2 / sigma_i V_i (W). kirchhoff: nodal potentials with
Holm conductances, galvanostatic or potentiostatic; Joule heat I^2/g of each contact split
between its two particles. ``film RF`` (ohm m^2, kirchhoff): a film (oxide, graphite foil) on the
electrodes, in series with each electrode contact's Holm constriction: 1/g = 1/(2 sigma_i a) +
RF/(pi a^2). ``preconditioner`` (solver cg): that of the distributed CG on each rank's block
(fixes/plugin/sinter_precond.h): its diagonal, its incomplete Cholesky factor IC(0), the
modified one, or the diagonal-only incomplete factor, plain or modified; default mdic
(fixes.distributed.DEFAULT_PRECONDITIONER),
the fastest at the benches' tolerance (coupler/bench/current.py). ``rtol`` (solver cg): the
CG's target ||b - A x|| <= R ||b||, b the pinned particles' currents through their contacts (zohdi)
or the anode's conductances (kirchhoff's unit problem); default ``auto``: RTOL_PER_TOL (1e-4)
times the smallest TOL of sinter/stagger (5e-8 at the paper's 5e-4), never below 1e-12. The
CG's error in J and in the Joule heat per atom measured at most 0.6 R (docs/profile_fields.md
sec. 6-7), so the solver stays 1e4 times below what the stagger's acceptance test resolves; a
number sets R itself (tests comparing rank counts to 1e-10 set 1e-12). It is a solver setting
only. Per-atom fields: d_current (J, or the current through a particle in A for kirchhoff),
d_joule (W), d_potential (kirchhoff, V).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coupler import api
from coupler.arrays import global_sum
from coupler.errors import ScriptError
from fixes import electric
from fixes.base import SinterFix
from fixes.distributed import DEFAULT_PRECONDITIONER, PRECONDITIONERS
from fixes.geometry import wall_contact_area
from fixes.linalg import PatternCache, SolverSettings
from fixes.local_solves import kirchhoff_current_local, zohdi_current_local


# rtol auto (the default): the CG's target relative residual per unit of the stagger's TOL, and
# its floor. Measured on the frozen bed (tests/scenes/in.frozen_bed, zohdi, 3 windows) against
# the 1e-12 solution: the largest per-atom deviation of J is 0.13-0.3 R and of the Joule heat
# 0.2-0.6 R at R = 1e-10, 1e-8, 1e-6 (temperatures 1e-4 R); 1e-4 TOL keeps the solver's error
# 1e4 times below what the stagger's acceptance test resolves (5e-8 at the paper's TOL 5e-4: the
# warm solves of bench coupling's 1e4 bed take ~12 iterations instead of 22.7 at 1e-12), and
# the floor keeps the accuracy study's tight references (TOL 1e-8) at the former 1e-12.
RTOL_PER_TOL = 1e-4
RTOL_FLOOR = 1e-12
PAPER_TOL = 5e-4   # coupler.coupling.settings.DEFAULT_TOL (fixes/ does not import the coupler's loop)


@dataclass
class ElectricParams:
    """The keywords of ``fix ID group sinter/electric`` (module docstring), with their defaults.

    Parameters
    ----------
    model : {"zohdi", "kirchhoff"}
        Current model (zohdi: eq 42-43).
    electrodes : list of (str, float)
        (wall fix ID, J* in A/m^2) of model zohdi.
    anode, cathode : str, optional
        Wall fix IDs of model kirchhoff.
    total_current : float, optional
        Galvanostatic total current (A) of model kirchhoff.
    voltage : float, optional
        Potentiostatic voltage (V) of model kirchhoff.
    sigma : list of float
        Electrical conductivity per atom type (S/m).
    absorption : float, optional
        The paper's absorption a of eq 35 (dimensionless; kirchhoff default 1).
    solver : {"cg", "direct", "sweep"}
        Linear solver (sweep: the paper's eq 43).
    preconditioner : {"jacobi", "ic0", "mic0", "dic", "mdic"}
        The distributed CG's preconditioner (solver cg).
    rtol : float, optional
        The CG's relative residual target ||b - A x|| / ||b|| (solver cg; dimensionless); None
        (``auto``): RTOL_PER_TOL times the stagger's smallest TOL, at least RTOL_FLOOR.
    sigma_law : tuple
        ("constant",) | ("sigmoid", theta_ref in K, K1, gamma1) | ("table", T in K, factor).
    circuit : bool
        True for ``circuit closed``.
    materials : list of fixes.materials.Material, optional
        ``material``: one per atom type (one: all types); sigma = 1 / rho_e(theta).
    film : float
        Electrode film resistance RF (ohm m^2) of model kirchhoff, in series per contact.
    """

    model: str = "zohdi"
    electrodes: list = field(default_factory=list)
    anode: str | None = None
    cathode: str | None = None
    total_current: float | None = None
    voltage: float | None = None
    sigma: list | None = None
    absorption: float | None = None
    solver: str = "cg"
    preconditioner: str = DEFAULT_PRECONDITIONER
    rtol: float | None = None
    sigma_law: tuple = ("constant",)
    circuit: bool = True
    materials: list | None = None
    film: float = 0.0

    def validate(self, kw) -> None:
        """The keywords together (raise through ``kw.error``); kirchhoff's default absorption."""
        if self.materials is not None:
            if self.sigma is not None or self.sigma_law != ("constant",):
                raise kw.error("give either material or sigma [sigma_law], not both")
            self.sigma = [1.0] * len(self.materials)
        if self.sigma is None:
            raise kw.error("missing keyword sigma (electrical conductivity per atom type, S/m)")
        if self.model == "zohdi":
            if not self.electrodes:
                raise kw.error("model zohdi needs at least one 'electrode WALL J'")
            if self.anode or self.cathode or self.total_current is not None or self.voltage is not None:
                raise kw.error("anode/cathode/current/voltage belong to model kirchhoff; "
                               "model zohdi uses 'electrode WALL J'")
            if self.absorption is None:
                raise kw.error("missing keyword absorption (the paper's a, 0 < a < 1)")
        else:
            if self.electrodes:
                raise kw.error("model kirchhoff uses 'anode WALL cathode WALL', not 'electrode'")
            if not (self.anode and self.cathode):
                raise kw.error("model kirchhoff needs 'anode WALL' and 'cathode WALL'")
            if (self.total_current is None) == (self.voltage is None):
                raise kw.error("model kirchhoff needs exactly one of 'current I' or 'voltage V'")
            if self.solver == "sweep":
                raise kw.error("solver sweep is the paper's reference for model zohdi only")
            if self.absorption is None:
                self.absorption = 1.0   # a contact dissipates I^2/g: all of it heats the particles
        if self.film and self.model != "kirchhoff":
            raise kw.error("film is an electrode resistance of model kirchhoff")


class ElectricFix(SinterFix):
    style = "electric"
    Params = ElectricParams
    provides = ("current", "joule_heating")
    fields = ("current", "joule")
    mask = api.SETUP | api.AFTER_MECHANICS | api.ACCEPT
    columns = (api.Column("current_mean", "{:>10.4g}", unit="A/m^2"),)
    post_fields = (api.PostField("current", "A/m^2", "current |J|"), api.PostField("joule", "W", "Joule heat"),
                   api.PostField("potential", "V", "potential"))
    outputs = (api.Output("current_solves"), api.Output("floating_particles"), api.Output("resistance", "Ohm"))
    global_vector = (
        api.Global("current", "A", "current through the bed: kirchhoff the supply's (0 on an open circuit); "
                   "zohdi the sum of J_i a_iw over the particles touching the first electrode"),
        api.Global("voltage", "V", "kirchhoff: the supply's voltage (I R galvanostatic; 0 on an open circuit); zohdi: 0"),
        api.Global("resistance", "Ohm", "kirchhoff: network resistance anode-cathode (0 on an open circuit); zohdi: 0"),
        api.Global("joule_power", "W", "total Joule heat rate, sum of d_joule"),
        api.Global("current_mean", "A/m^2", "mean d_current (zohdi: J in A/m^2; kirchhoff: A)"),
        api.Global("floating", "", "particles outside every closed circuit"),
    )
    hint = "fix ID all sinter/electric ..."
    needs_plugin = True     # the distributed solve's ghost exchange is the plugin's fix SINTER/COMM
    #: (keyword, argument, physical dimension) of every number it reads (coupler/units.py)
    keyword_units = (("electrode", "J", "current density"), ("current", "I", "current"),
                     ("voltage", "V", "voltage"), ("sigma", "S", "electrical conductivity"),
                     ("absorption", "a", "1"), ("sigma_law sigmoid", "theta_ref", "temperature"),
                     ("sigma_law sigmoid", "K1 gamma1", "1"), ("sigma_law table", "T", "temperature"),
                     ("sigma_law table", "F", "1"), ("film", "RF", "area resistance"))

    def parse(self, kw) -> None:
        p = self.params
        while kw.more():
            word = kw.keyword()
            if word == "model":
                p.model = kw.choice("model", ("zohdi", "kirchhoff"))
            elif word == "electrode":
                p.electrodes.append((kw.next_word("electrode wall fix ID"), kw.float("electrode current")))
            elif word == "anode":
                p.anode = kw.next_word("anode wall fix ID")
            elif word == "cathode":
                p.cathode = kw.next_word("cathode wall fix ID")
            elif word == "current":
                p.total_current = kw.float("current", 0.0)
            elif word == "voltage":
                p.voltage = kw.float("voltage", 0.0)
            elif word == "sigma":
                p.sigma = kw.floats("sigma", 0.0)
            elif word == "material":
                from fixes.materials import MaterialError, is_material_word, load

                names = [kw.next_word("material name")]
                while kw.more() and is_material_word(kw.peek()):
                    names.append(kw.next_word("material name"))
                try:
                    p.materials = [load(name).in_units(kw.units) for name in names]
                except MaterialError as err:
                    raise kw.error(str(err)) from None
                for m in p.materials:
                    if not m.has("electrical_resistivity"):
                        raise kw.error(f"material {m.name} has no electrical_resistivity")
            elif word == "preconditioner":
                p.preconditioner = kw.choice("preconditioner", PRECONDITIONERS)
            elif word == "rtol":
                if kw.peek() == "auto":
                    kw.next_word("rtol")
                    p.rtol = None
                else:
                    p.rtol = kw.float("rtol", 0.0, 0.1, low_open=True)
            elif word == "absorption":
                p.absorption = kw.float("absorption", 0.0, 1.0)
            elif word == "solver":
                p.solver = kw.choice("solver", ("cg", "direct", "sweep"))
            elif word == "film":
                p.film = kw.float("film", 0.0)
            elif word == "circuit":
                p.circuit = kw.choice("circuit", ("closed", "any")) == "closed"
            elif word == "sigma_law":
                law = kw.choice("sigma_law", ("constant", "sigmoid", "table"))
                if law == "sigmoid":
                    p.sigma_law = (law, kw.float("theta_ref", 0.0, low_open=True), kw.float("K1", -1.0,
                                   low_open=True), kw.float("gamma1"))
                elif law == "table":
                    temps, factors = kw.table("sigma_law table")
                    if min(factors) < 0:
                        raise kw.error("sigma_law table factors must be >= 0")
                    p.sigma_law = (law, temps, factors)
                else:
                    p.sigma_law = (law,)
            else:
                raise kw.unknown(word)

    def init(self) -> None:
        if self.model == "kirchhoff":
            self.fields = ("current", "joule", "potential")
        self.solver_settings = SolverSettings(method="direct" if self.solver == "direct" else "cg",
                                              rtol=RTOL_FLOOR if self.rtol is None else self.rtol)
        self.patterns = PatternCache()   # the sparsity pattern of the last graph's system
        self.preconditioner = self.params.preconditioner   # compiled, built per solve (sinter_precond.h)
        self.clusters = {}               # the last cluster search, reused while no contact changes
        self.applied = None              # kirchhoff: the last applied voltage (V), for the warm start
        self.iterations = 0              # CG iterations of all solves so far
        self.last_solution = None
        self.n_floating = 0
        self.solves = 0
        self.skipped_note = None
        self.heats = self.absorption > 0.0
        self._labels_for, self._cluster = None, None
        if not self.heats:   # current only: no Joule heating effect, no d_joule field
            self.provides = ("current",)
            self.fields = tuple(f for f in self.fields if f != "joule")

    @property
    def walls(self) -> tuple[str, ...]:
        if self.model == "zohdi":
            return tuple(w for w, _ in self.electrodes)
        return (self.anode, self.cathode)

    def check(self, scene) -> None:
        walls = self.walls
        twice = sorted({w for w in walls if walls.count(w) > 1})
        if twice:
            raise self.error(f"wall {twice[0]} is named as two electrodes: a wall cannot close a circuit "
                             "with itself (give each electrode its own wall fix)")
        for wall in self.walls:
            if wall not in scene.wall_fixes:
                raise self.error(f"electrode {wall} is not a wall fix of this script "
                                 "(fix ID group wall/gran ... contacts)")
            _, cmd, words = scene.wall_fixes[wall]
            if "contacts" not in words:
                raise ScriptError(f"fix {wall} is an electrode of fix {self.id} sinter/electric: "
                                  "give it the keyword 'contacts'", cmd.where)
        if self.heats and not any(cls.style == "thermal" for cls, _ in scene.declared):
            raise self.error("Joule heating needs a temperature field: add 'fix ID all sinter/thermal ...' "
                             "(or absorption 0 for current only)")

    # ---- coefficients -------------------------------------------------------------------
    def conductivity(self, graph, theta=None) -> np.ndarray:
        """sigma_i (S/m) per particle from its type and, with sigma_law, its temperature.

        Parameters
        ----------
        graph : coupler.graph.ContactGraph
            The particles (their types).
        theta : array_like, shape (n,), optional
            Temperatures (K); without them sigma_law is not applied (a material is taken at 300 K).

        Returns
        -------
        numpy.ndarray, shape (n,)
            sigma_i (S/m).

        Raises
        ------
        coupler.errors.ScriptError
            The box has an atom type the ``sigma`` or ``material`` list has no entry for.
        """
        if self.materials is not None:
            return self._material_conductivity(graph, theta)
        table = np.asarray(self.sigma)
        if len(table) == 1:
            sigma = np.full(graph.n, table[0])
        else:
            if graph.n and graph.type.max() > len(table):
                raise self.error(f"sigma has {len(table)} values but the box has atom type {graph.type.max()}")
            sigma = table[graph.type - 1]
        law = self.sigma_law[0]
        if law == "sigmoid" and theta is not None:
            sigma = sigma * electric.SigmoidConductivity(1.0, *self.sigma_law[1:])(theta)
        elif law == "table" and theta is not None:
            sigma = sigma * np.interp(theta, self.sigma_law[1], self.sigma_law[2])
        return sigma

    def _material_conductivity(self, graph, theta) -> np.ndarray:
        """1 / rho_e(theta) (S/m) of each particle's material (by type)."""
        theta = np.full(graph.n, 300.0) if theta is None else np.asarray(theta, dtype=float)
        if len(self.materials) == 1:
            return 1.0 / self.materials[0].at("electrical_resistivity", theta)
        if graph.n and graph.type.max() > len(self.materials):
            raise self.error(f"material has {len(self.materials)} names but the box has atom type {graph.type.max()}")
        sigma = np.empty(graph.n)
        for t, m in enumerate(self.materials, start=1):   # a loop over types, not particles
            mine = graph.type == t
            sigma[mine] = 1.0 / m.at("electrical_resistivity", theta[mine])
        return sigma

    # ---- stages --------------------------------------------------------------------------
    def setup(self, ctx) -> None:
        self.solve(ctx)

    def after_mechanics(self, ctx) -> None:
        if ctx.settings.current == "iteration":
            self.solve(ctx)

    def reads_temperature_iterate(self) -> bool:
        """Whether sigma depends on the temperature (a material or a ``sigma_law``): only then do
        its solves read ``d_temperature``."""
        return self.materials is not None or self.sigma_law[0] != "constant"

    def repeats_at_same_positions(self, settings) -> bool:
        """``current accepted`` (the paper's): no solve inside the iteration; ``current iteration``
        solves with the iterate's temperatures (sigma_law), so an iteration is no repeat."""
        return settings.current != "iteration"

    def accept(self, ctx) -> None:
        if ctx.settings.current == "accepted":
            self.solve(ctx)

    def solve(self, ctx) -> None:
        """Current and Joule heat at the current positions; writes the fields.

        Solves eq 42 (zohdi) or the Kirchhoff network, then the Joule heat (eq 35 for zohdi). With no
        particle touching an electrode, or an open circuit, the fields are zeroed and the reason noted.
        ``solver cg`` solves on each rank's own rows (distributed PCG, fixes.local_solves); ``direct``
        and ``sweep`` (the serial references) solve the gathered global graph on every rank.

        Parameters
        ----------
        ctx : coupler.api.Context
            The coupling context (engine, graph, settings).

        Returns
        -------
        None
        """
        graph = ctx.graph if ctx.graph is not None else ctx.build_graph()
        if self.solver == "cg":
            self._solve_local(ctx, graph.local)
        else:
            self._solve_global(ctx, graph)

    def solver_rtol(self, settings) -> float:
        """The distributed CG's relative residual target: ``rtol`` when given, else (``auto``)
        RTOL_PER_TOL times the smallest TOL of the stagger's settings, at least RTOL_FLOOR.

        Parameters
        ----------
        settings : coupler.coupling.settings.StaggerSettings or None
            The run's stagger settings (None: the paper's TOL).

        Returns
        -------
        float
            Dimensionless.
        """
        if self.rtol is not None:
            return self.rtol
        tol = getattr(settings, "tol", PAPER_TOL)
        tol = min([tol, *getattr(settings, "tolerances", {}).values()])
        return max(RTOL_FLOOR, RTOL_PER_TOL * tol)

    def _solve_local(self, ctx, g) -> None:
        """Distributed: rows of this rank's own atoms, ghosts by LAMMPS's communication."""
        eng = ctx.engine
        # sigma(theta) only with a material or a sigma_law: else no ghost exchange for theta
        depends = self.reads_temperature_iterate()
        theta = g.spread(eng.field("temperature")) if depends and "temperature" in eng.fields else None
        sigma = self.conductivity(g, theta)
        a, area = g.pair_geometry()   # shared with sinter/thermal: once per graph
        touching = {w: g.walls[w] for w in self.walls}
        (touches,) = g.allsum([sum(len(t.index) for t in touching.values())])
        if touches == 0:
            return self._skip(ctx, eng.natoms, "no particle touches an electrode")
        own = g.own
        if self.model == "zohdi":
            res = zohdi_current_local(g, area, [(touching[w].index, J) for w, J in self.electrodes],
                                      closed=self.circuit, x0=np.array(eng.field("current")),
                                      rtol=self.solver_rtol(ctx.settings),
                                      preconditioner=self.preconditioner, patterns=self.patterns,
                                      memo=self.clusters)
            if res.open_circuit:
                return self._skip(ctx, eng.natoms, "open circuit (no cluster touches two electrodes)")
            current = res.J
            joule = electric.zohdi_joule_heat(res.J, sigma[own], g.volume[own], self.absorption)
        else:
            anode, cathode = touching[self.anode], touching[self.cathode]
            a_anode, area_anode = wall_contact_area(g.radius[anode.index], anode.overlap)
            a_cathode, area_cathode = wall_contact_area(g.radius[cathode.index], cathode.overlap)
            warm = (np.array(eng.field("potential")) / self.applied
                    if self.applied is not None and np.isfinite(self.applied) and self.applied != 0 else None)
            res = kirchhoff_current_local(
                g, electric.holm_conductance(sigma[g.i], sigma[g.j], a),
                anode.index, self._electrode(sigma[anode.index], a_anode, area_anode),
                cathode.index, self._electrode(sigma[cathode.index], a_cathode, area_cathode),
                total_current=self.total_current, voltage=self.voltage, x0=warm,
                rtol=self.solver_rtol(ctx.settings),
                preconditioner=self.preconditioner, patterns=self.patterns, memo=self.clusters)
            self.applied = res.voltage
            self.resistance = res.resistance
            self._note_open(ctx)
            eng.field("potential")[...] = res.potential
            current, joule = res.particle_current, self.absorption * res.joule_heat
        self.skipped_note = None
        self.n_floating = res.n_floating
        self.iterations += res.iterations
        eng.field("current")[...] = current
        if self.heats:
            eng.field("joule")[...] = joule
        self.solves += 1

    def _note_open(self, ctx) -> None:
        open_circuit = not np.isfinite(self.resistance)
        if open_circuit and not getattr(self, "open_noted", False):
            ctx.warn(f"fix {self.id}: no conducting path from anode {self.anode} to cathode "
                     f"{self.cathode}: the supply delivers 0 A (resistance null) until one forms")
        self.open_noted = open_circuit

    def _solve_global(self, ctx, g) -> None:
        """The serial references (``solver direct|sweep``): the global view on every rank."""
        eng = ctx.engine
        theta = g.collect(eng.field("temperature")) if "temperature" in eng.fields else None
        sigma = self.conductivity(g, theta)
        a, area = g.pair_geometry()   # shared with sinter/thermal: once per graph
        touching = {w: g.walls[w] for w in self.walls}
        if not any(len(t.index) for t in touching.values()):
            return self._skip(ctx, g.n, "no particle touches an electrode")
        if self.model == "zohdi":
            index = np.concatenate([touching[w].index for w, _ in self.electrodes])
            value = np.concatenate([np.full(len(touching[w].index), J) for w, J in self.electrodes])
            if self.circuit:
                index, value = self._closed_circuit(g, area, touching, index, value)
                if len(index) == 0:
                    return self._skip(ctx, g.n, "open circuit (no cluster touches two electrodes)")
        self.skipped_note = None
        if self.model == "zohdi":
            current, joule = self._zohdi(g, area, index, value, sigma)
        else:
            current, joule = self._kirchhoff(g, a, touching, sigma, eng)
            self._note_open(ctx)
        eng.field("current")[...] = current[g.own]
        if self.heats:
            eng.field("joule")[...] = joule[g.own]
        self.solves += 1

    def _skip(self, ctx, n_particles: int, why: str) -> None:
        """Nothing can carry current: zero fields, no solve; say so once per reason."""
        if self.skipped_note != why:
            ctx.note(f"sinter: fix {self.id}: {why}: no current solve (J = 0) until that changes")
            self.skipped_note = why
        for name in self.fields:
            ctx.engine.field(name)[...] = 0.0
        self.n_floating = n_particles

    def _zohdi(self, g, area, index, value, sigma):
        x0 = self._warm_start(g)
        if self.solver == "sweep":
            res = electric.zohdi_current_sweep(g.n, g.i, g.j, area, index, value, x0=x0)
        else:
            res = electric.zohdi_current(g.n, g.i, g.j, area, index, value, x0=x0, solver=self.solver_settings,
                                         labels=self._labels(g, area), patterns=self.patterns)
        self._remember(g, res.J)
        self.n_floating = res.n_floating
        joule = electric.zohdi_joule_heat(res.J, sigma, g.volume, self.absorption)
        return res.J, joule

    def _labels(self, g, area):
        """Contact clusters of this graph, computed once (the closed-circuit test and the
        solve both need them)."""
        if self._labels_for is not g:
            self._labels_for, self._cluster = g, electric.cluster_labels(g.n, g.i, g.j, area > 0.0)
        return self._cluster

    def _closed_circuit(self, g, area, touching, index, value):
        """Keep the electrode contacts of clusters that touch two or more electrodes.

        Our reading of the paper's process (docs/model.md sec. 7): current flows when the powder
        closes the circuit between the electrified walls. A cluster touching one electrode
        only (the poured bed before the platen arrives, the compact after release) carries
        none, so Joule heating stops and the compact cools by conduction in phase 3.
        ``circuit any`` gives eq 42 as printed (one electrode electrifies its cluster)."""
        label = self._labels(g, area)
        which = np.concatenate([np.full(len(touching[w].index), k) for k, (w, _) in enumerate(self.electrodes)])
        # distinct (cluster, electrode) pairs, then the clusters reached by two or more electrodes
        pairs = np.unique(np.stack([label[index], which]), axis=1) if len(index) else np.zeros((2, 0), int)
        clusters, count = np.unique(pairs[0], return_counts=True)
        live = np.isin(label[index], clusters[count >= 2])
        return index[live], value[live]

    def _kirchhoff(self, g, a, touching, sigma, eng):
        anode, cathode = touching[self.anode], touching[self.cathode]
        a_anode, area_anode = wall_contact_area(g.radius[anode.index], anode.overlap)
        a_cathode, area_cathode = wall_contact_area(g.radius[cathode.index], cathode.overlap)
        res = electric.kirchhoff_current(
            g.n, g.i, g.j, electric.holm_conductance(sigma[g.i], sigma[g.j], a),
            anode.index, self._electrode(sigma[anode.index], a_anode, area_anode),
            cathode.index, self._electrode(sigma[cathode.index], a_cathode, area_cathode),
            total_current=self.total_current, voltage=self.voltage, x0=self._warm_start(g),
            solver=self.solver_settings, patterns=self.patterns)
        self._remember(g, res.unit_potential)
        self.n_floating = res.n_floating
        self.resistance = res.resistance

        eng.field("potential")[...] = res.potential[g.own]
        return res.particle_current, self.absorption * res.joule_heat

    def _electrode(self, sigma, a, area) -> np.ndarray:
        """Electrode contact conductances (S): Holm's 2 sigma a, with ``film`` RF/area in series."""
        holm = electric.electrode_conductance(sigma, a)
        if not self.film:
            return holm
        return 1.0 / (1.0 / holm + self.film / area)

    def _warm_start(self, g):
        """The last solution, re-ordered to this graph by atom tag (atoms migrate and re-sort)."""
        if self.last_solution is None:
            return None
        tags, values = self.last_solution
        lookup = np.zeros(max(int(tags.max()), int(g.tag.max())) + 1)
        lookup[tags] = values
        return lookup[g.tag]

    def _remember(self, g, values) -> None:
        self.last_solution = (g.tag.copy(), np.asarray(values).copy())

    def state(self) -> dict:
        # applied: the kirchhoff warm start (potential / applied), so a resumed run iterates bitwise
        return {"last_solution": self.last_solution, "n_floating": self.n_floating, "solves": self.solves,
                "applied": self.applied if self.applied is not None and np.isfinite(self.applied) else None}

    def load_state(self, state: dict) -> None:
        self.last_solution, self.n_floating, self.solves = (state["last_solution"], state["n_floating"],
                                                            state["solves"])
        self.applied = state.get("applied")   # absent in states written before the distributed solve

    # ---- output ----------------------------------------------------------------------------
    def values(self, ctx) -> dict:
        eng = ctx.engine
        total = global_sum(eng.comm, eng.field("current").sum())
        return {"current_mean": total / max(eng.natoms, 1)}

    def global_values(self, ctx) -> dict:
        eng, nan = ctx.engine, float("nan")
        out = {"current_mean": self.values(ctx)["current_mean"], "floating": float(self.n_floating),
               "joule_power": global_sum(eng.comm, float(np.sum(eng.field("joule")))) if self.heats else 0.0,
               "voltage": nan, "resistance": nan}
        if self.model == "kirchhoff":
            resistance = getattr(self, "resistance", np.inf)
            closed = bool(np.isfinite(resistance))
            if self.total_current is not None:
                out["current"] = self.total_current if closed else 0.0
                out["voltage"] = self.total_current * resistance if closed else nan
            else:
                out["voltage"] = self.voltage
                out["current"] = self.voltage / resistance if closed else 0.0
            out["resistance"] = resistance
        else:
            out["current"] = self._electrode_current(ctx)
        return out

    def _electrode_current(self, ctx) -> float:
        """sum_i J_i a_iw (A) over this rank's particles touching the first electrode (eq 42's J
        times the particle-wall contact area), summed over ranks."""
        graph, eng = ctx.last_graph, ctx.engine
        if graph is None:
            return 0.0
        g = graph.local   # this rank's wall contacts are own atoms (no global view)
        touch = g.walls[self.electrodes[0][0]]
        area, _ = wall_contact_area(g.radius[touch.index], touch.overlap)
        current = np.asarray(eng.field("current"))[touch.index]
        return global_sum(eng.comm, float(np.sum(np.abs(current) * area)))

    def summary(self) -> dict:
        out = {"current_solves": self.solves, "floating_particles": self.n_floating}
        if self.model == "kirchhoff" and hasattr(self, "resistance"):
            out["resistance"] = self.resistance
        return out

