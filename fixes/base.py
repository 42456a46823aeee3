"""The base of every sinter fix.

A sinter fix is declared in a LAMMPS script with LAMMPS's own fix syntax::

    fix ID group sinter/NAME keyword value ...

Everything the coupler needs to know about a fix is declared in the fix's own module, as class
attributes (coupler/api.py explains each): ``style``, ``provides``/``needs``/``uses``, ``fields``,
``mask`` (the hooks it implements, as LAMMPS's ``Fix::setmask``), ``columns`` (coupling.csv and
terminal), ``converge`` (fields the stagger converges), ``post_fields`` (``sinter post``),
``outputs`` (summary.json), ``global_vector`` (f_ID[n] in LAMMPS) and ``feeds_mechanics``. Its
keywords are parsed into ``params``, an
instance of the fix's ``Params`` dataclass (defaults there, validated by ``Params.validate``).

A fix's parameters live in ``self.params``; they also read as attributes of the fix
(``self.sigma`` is ``self.params.sigma``: :meth:`SinterFix.__getattr__`), so a fix's physics code
reads its parameters by name.

Like MDAnalysis's AnalysisBase, the coupler owns the loop and calls the hooks named after the
stage of the paper's Algorithm 1 they serve (coupler/coupling/loop.py has the order); each hook
gets a :class:`coupler.api.Context`:

``setup(ctx)``             once before the first coupled window: create and initialise fields
``begin_run(ctx)``         at the start of every coupled run: take in what the script changed
``before_mechanics(ctx)``  write what LAMMPS reads in the next mechanics pass (stiffness factors)
``mechanics_force(engine, fext)``  every mechanics step, forces through ``fix external`` (bonds)
``after_mechanics(ctx)``   positions r^{L+1,K} are known: compute this fix's field at t+dt
``accept(ctx)``            the window is accepted: commit the state the next window starts from
``reject(ctx)``            the window is redone from its checkpoint: forget trial state
``max_window(ctx)``        the longest next window this fix's update stays well-behaved for
"""
from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

from coupler import api
from coupler.errors import ScriptError, Where
from coupler.keywords import Keywords


@functools.lru_cache(maxsize=None)
def _param_names(params_class) -> frozenset:
    """The field names of a Params dataclass."""
    return frozenset(f.name for f in dataclasses.fields(params_class))


@dataclass
class NoParams:
    """A fix without keywords."""

    def validate(self, kw: Keywords) -> None:
        """Check the values together (raise through ``kw.error``).

        Parameters
        ----------
        kw : Keywords
            The line's keywords, for errors.
        """


class SinterFix:
    """One ``fix ID group sinter/NAME ...`` line of a script.

    Parameters
    ----------
    fix_id, group : str
        The fix ID and group of the line.
    args : list of str
        The keywords after ``sinter/NAME``.
    where : Where
        The script line.
    units : str
        The script's unit style (coupler/units.py): the keywords are read in it, and the
        material library's SI values are converted into it.
    """

    style: str = ""
    #: the fix's keyword parameters: a dataclass with defaults and a ``validate(kw)`` method
    Params: type = NoParams
    #: effects this fix switches on, e.g. ("current",) -- listed in summary.json ``effects``
    provides: tuple[str, ...] = ()
    #: effects or fields that must be provided by another fix (or the mechanics) first
    needs: tuple[str, ...] = ()
    #: effects or fields read when another fix provides them (they order the fixes, no error)
    uses: tuple[str, ...] = ()
    #: per-atom fields (``d_NAME``) this fix owns
    fields: tuple[str, ...] = ()
    #: the stage hooks this fix implements (coupler.api bits), as LAMMPS's Fix::setmask
    mask: int = 0
    #: coupling.csv columns (and terminal columns, those with a format)
    columns: tuple[api.Column, ...] = ()
    #: fields the stagger converges (eq 47), one error measure each
    converge: tuple[api.Converged, ...] = ()
    #: per-atom fields ``sinter post`` analyses
    post_fields: tuple[api.PostField, ...] = ()
    #: global outputs: the totals this fix adds to summary.json
    outputs: tuple[api.Output, ...] = ()
    #: global outputs in LAMMPS: f_ID[n] is the n-th entry (from 1), valued by ``global_values``
    global_vector: tuple[api.Global, ...] = ()
    #: (keyword, argument, physical dimension) of every number the fix reads: the units table of
    #: the README and the unit-style conversion of tests/test_units.py come from it (coupler/units.py)
    keyword_units: tuple[tuple[str, str, str], ...] | None = None
    #: whether this fix changes what the mechanics feels (softening): then the stagger must
    #: re-run the mechanics when ``mechanics_inputs`` change
    feeds_mechanics: bool = False
    #: the message "a fix that provides this" names, when another fix needs it
    hint: str = ""
    #: whether the fix needs the project's LAMMPS plugin loaded (its C++ half, fixes/plugin)
    needs_plugin: bool = False

    def __init__(self, fix_id: str, group: str, args: list[str], where: Where, units: str = "si"):
        self.id = fix_id
        self.group = group
        self.where = where
        self.units = units
        self.seconds = 0.0
        self.params = self.Params()
        kw = Keywords(args, where, f"fix {fix_id} sinter/{self.style}", units=units)
        self.parse(kw)
        self.params.validate(kw)
        self.init()

    def __getattr__(self, name: str):
        # only reached when normal look-up fails: a parameter of self.params (the names of a
        # Params class looked up once: the stagger's hooks read parameters ~30 times a window)
        params = self.__dict__.get("params")
        if params is not None and name in _param_names(type(params)):
            return getattr(params, name)
        raise AttributeError(f"{type(self).__name__} has no attribute {name!r}")

    @classmethod
    def check_mask(cls) -> list[str]:
        """Disagreements between ``mask`` and the methods the class overrides (empty: none).

        Returns
        -------
        list of str
            One line per hook declared but not implemented, or implemented but not declared.
        """
        problems = []
        for bit, hook in api.HOOKS.items():
            implemented = getattr(cls, hook) is not getattr(SinterFix, hook)
            declared = bool(cls.mask & bit)
            if implemented and not declared:
                problems.append(f"implements {hook} but its mask does not declare it")
            elif declared and not implemented:
                problems.append(f"declares {hook} in its mask but does not implement it")
        return problems

    def has(self, bit: int) -> bool:
        """Whether this fix implements the hook ``bit`` (a coupler.api mask bit).

        Parameters
        ----------
        bit : int
            A coupler.api mask bit.

        Returns
        -------
        bool
        """
        return bool(self.mask & bit)

    # ---- parsing ----------------------------------------------------------------------
    def parse(self, kw: Keywords) -> None:
        """Read this fix's keywords into ``self.params`` (raise ScriptError through ``kw``).

        Parameters
        ----------
        kw : Keywords
            The keywords after ``sinter/NAME``.
        """
        kw.finish()

    def init(self) -> None:
        """After parsing: set up the fix's working state from ``self.params``."""

    def check(self, scene) -> None:
        """Before step 0: validate against the rest of the script (walls, pair style...).

        Parameters
        ----------
        scene : coupler.readahead.Scene
            What the read-ahead found (walls, pair styles, fixes).
        """

    def error(self, message: str) -> ScriptError:
        """A ScriptError naming this fix and its line.

        Parameters
        ----------
        message : str

        Returns
        -------
        ScriptError
        """
        return ScriptError(f"fix {self.id} sinter/{self.style}: {message}", self.where)

    # ---- stage hooks (defaults do nothing) --------------------------------------------
    def attach(self, engine) -> None:
        """The fix line is reached (a fresh run or one resumed from a checkpoint): the engine
        this fix reads from (declare() and setup() then run only in a fresh run).

        Parameters
        ----------
        engine : Engine
        """
        self.engine = engine

    def declare(self, engine) -> None:
        """The fix line is reached in the script: its fields exist now; set initial values.

        Parameters
        ----------
        engine : Engine
        """

    def setup(self, ctx) -> None:
        """Once, before the first coupled window: initialise the fields.

        Parameters
        ----------
        ctx : coupler.api.Context
            The window context (engine, dt, phi, iteration, graph, note/warn).
        """
        pass

    def begin_run(self, ctx) -> None:
        """At the start of every coupled ``run``: take in what script commands changed in
        between (e.g. ``set ... d_temperature``).

        Parameters
        ----------
        ctx : coupler.api.Context
            The window context (engine, dt, phi, iteration, graph, note/warn).
        """

    def before_mechanics(self, ctx) -> None:
        """Write what LAMMPS reads in the next mechanics pass (theta^{L+1,K-1}).

        Parameters
        ----------
        ctx : coupler.api.Context
            The window context (engine, dt, phi, iteration, graph, note/warn).
        """
        pass

    def mechanics_force(self, engine, fext) -> None:
        """Add this fix's forces (N) on the local atoms to ``fext`` (nlocal x 3), every
        mechanics step (``fix external``); ``engine`` gives positions, ghosts too.

        Parameters
        ----------
        engine : Engine
            Positions (ghosts too).
        fext : ndarray
            (nlocal, 3) forces (N), added to.
        """

    def after_mechanics(self, ctx) -> None:
        """Positions r^{L+1,K} are known: this fix's field at t + dt.

        Parameters
        ----------
        ctx : coupler.api.Context
            The window context (engine, dt, phi, iteration, graph, note/warn).
        """
        pass

    def accept(self, ctx) -> None:
        """The window is accepted: commit the state the next window starts from.

        Parameters
        ----------
        ctx : coupler.api.Context
            The window context (engine, dt, phi, iteration, graph, note/warn).
        """
        pass

    def reject(self, ctx) -> None:
        """The window is redone from its checkpoint: forget trial state.

        Parameters
        ----------
        ctx : coupler.api.Context
            The window context (engine, dt, phi, iteration, graph, note/warn).
        """
        pass

    def max_window(self, ctx) -> float:
        """Longest coupling window (s) this fix's update stays well-behaved for, from the
        accepted state (the stagger caps the next window by it); inf: no limit.

        Parameters
        ----------
        ctx : coupler.api.Context
            The window context (engine, dt, phi, iteration, graph, note/warn).

        Returns
        -------
        float
            Seconds; inf: no limit.
        """
        return float("inf")

    def mechanics_inputs(self):
        """What this fix feeds the mechanics (compared between iterations; local arrays).

        Returns
        -------
        ndarray or None
            The local per-atom values LAMMPS reads (e.g. stiffness factors); None: nothing.
        """
        return None

    def repeats_at_same_positions(self, settings) -> bool:
        """Whether ``after_mechanics`` gives bitwise the same result when called again at the same
        positions within a window: it depends on the positions and the window's start state
        only, not on the latest iterate of a field (the stagger then infers an iteration whose
        pass would repeat the previous one, instead of running it; coupler/coupling/loop.py).
        Conservative default: only a fix without ``after_mechanics``.

        Parameters
        ----------
        settings : coupler.coupling.settings.StaggerSettings
            The coupling settings (e.g. ``current iteration`` makes the current an iterate).

        Returns
        -------
        bool
        """
        return not self.has(api.AFTER_MECHANICS)

    def column_units(self) -> dict[str, str]:
        """The SI unit of each of its coupling.csv columns, as declared (``Column.unit``); a fix
        whose units depend on its parameters (the current's model) overrides it.

        Returns
        -------
        dict of str to str
            Column name -> unit text ("" for none).
        """
        return {c.name: c.unit for c in self.columns}

    def reads_temperature_iterate(self) -> bool:
        """Whether this fix's ``after_mechanics`` or ``accept`` reads ``d_temperature`` (a window's
        iterate theta^{L+1,K}, before sinter/thermal's accept re-solves it). When no hook between
        sinter/thermal's ``after_mechanics`` and its ``accept`` reads it and the window is
        accepted whatever its fields (nothing feeds the mechanics), sinter/thermal solves eq 36
        once per window, at the accept (fixes/fix_thermal.py ``_trial_unread``). Conservative
        default: True for a fix with either hook.

        Returns
        -------
        bool
        """
        return self.has(api.AFTER_MECHANICS) or self.has(api.ACCEPT)

    def values(self, ctx) -> dict:
        """Values of this fix's declared ``columns`` for the accepted window just finished.

        Parameters
        ----------
        ctx : coupler.api.Context
            The window context (engine, dt, phi, iteration, graph, note/warn).

        Returns
        -------
        dict
            Column name -> value, for the declared ``columns``.
        """
        return {}

    def global_values(self, ctx) -> dict:
        """Values of the declared ``global_vector`` at the accepted state (collective: every rank
        returns the same numbers).

        Parameters
        ----------
        ctx : coupler.api.Context
            The window context (its ``last_graph`` is the accepted state's).

        Returns
        -------
        dict
            Global name -> value (units as declared); a missing name is NaN.
        """
        return {}

    def new_atoms(self, ctx, tags) -> None:
        """Atoms this fix has not seen appeared (create_atoms between runs, fix pour or fix
        deposit): give them the fields' initial values and grow what is kept by atom tag.
        Collective (every rank gets the same ``tags``). The default: its ``fields`` start at 0
        in them (no current, no Joule heat before the next solve). Never leave them as they
        are: LAMMPS leaves a created atom's custom properties at whatever its memory slot held,
        on more than one rank a ghost atom's values (a deposited atom then took a neighbour's
        Joule heat into its first heat solve on 2 ranks, none on 1).

        Parameters
        ----------
        ctx : coupler.api.Context
            Its ``graph`` includes the new atoms.
        tags : ndarray of int
            The new atoms' IDs, sorted, on every rank.
        """
        if self.fields:
            import numpy as np

            eng = ctx.engine
            fresh = np.isin(eng.tags(), tags)
            for name in self.fields:
                eng.field(name)[fresh] = 0.0

    def summary(self) -> dict:
        """Totals this fix adds to summary.json.

        Returns
        -------
        dict
            Output name -> value (units as the fix's ``outputs`` declare).
        """
        return {}

    def share_state(self, comm) -> None:
        """Bring state kept rank by rank together, so that :meth:`state` (called on rank 0
        only) sees all of it. Collective; called on every rank before a checkpoint.

        Parameters
        ----------
        comm : mpi4py.MPI.Comm
        """

    def state(self) -> dict:
        """What a restart must keep besides the per-atom fields (bond lists, counters).

        Returns
        -------
        dict
            Picklable; :meth:`load_state` takes it back.
        """
        return {}

    def load_state(self, state: dict) -> None:
        """Take back what :meth:`state` returned (a restart).

        Parameters
        ----------
        state : dict
        """
        pass
