"""What a sinter fix declares about itself and what it is handed: the narrow API of the fixes.

A fix (fixes/base.py, ``SinterFix``) declares, as class attributes, everything the coupler needs to
know about it, so that adding a fix touches only its own module:

- ``mask``: the stage hooks it implements, as LAMMPS's ``Fix::setmask`` (bits below); the coupler
  calls a hook only for the fixes whose mask has it, and refuses before step 0 a fix whose mask
  and methods disagree;
- ``provides`` / ``needs`` / ``uses``: effects and fields it provides, requires, or reads when
  present (the coupler checks the chain before step 0 and orders the fixes by it);
- ``fields``: its per-atom fields (``d_NAME``);
- ``columns``: its coupling.csv columns (:class:`Column`);
- ``converge``: the fields the stagger must converge (:class:`Converged`, the paper's w norms,
  eq 47), with their coupling.csv error column and tolerance keyword;
- ``post_fields``: per-atom fields ``sinter post`` analyses (:class:`PostField`);
- ``outputs``: the global outputs (totals) it adds to summary.json (:class:`Output`);
- ``global_vector``: its global outputs in LAMMPS, f_ID[1..N] of the fix's own ID (:class:`Global`),
  usable in thermo_style custom, variables, fix print and fix ave/* like any LAMMPS fix's vector.

Inside a coupled run a fix's hooks receive a :class:`Context`: the engine (the gate to LAMMPS), the
window (dt, phi, iteration), the contact graph, and ``note``/``warn`` for messages. It never sees
the runner or the stagger. This module imports nothing of the project above coupler.errors.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

# ---- stage mask (LAMMPS's FixConst idiom): which hooks a fix implements ------------------------
SETUP = 1 << 0              # once, before the first coupled window: initialise fields
BEGIN_RUN = 1 << 1          # at the start of every coupled run: take in what the script changed
BEFORE_MECHANICS = 1 << 2   # write what LAMMPS reads in the next mechanics pass
MECHANICS_FORCE = 1 << 3    # every mechanics step: forces through fix external
AFTER_MECHANICS = 1 << 4    # positions r^{L+1,K} known: compute the field at t + dt
ACCEPT = 1 << 5             # the window is accepted: commit the state the next one starts from
REJECT = 1 << 6             # the window is redone from its checkpoint: forget trial state
MAX_WINDOW = 1 << 7         # the fix caps the next coupling window

#: mask bit -> the SinterFix method that implements it
HOOKS = {SETUP: "setup", BEGIN_RUN: "begin_run", BEFORE_MECHANICS: "before_mechanics",
         MECHANICS_FORCE: "mechanics_force", AFTER_MECHANICS: "after_mechanics", ACCEPT: "accept",
         REJECT: "reject", MAX_WINDOW: "max_window"}


@dataclass(frozen=True)
class Column:
    """A coupling.csv column of an accepted window.

    Parameters
    ----------
    name : str
        Column name in coupling.csv.
    fmt : str, optional
        ``str.format`` spec of a short display (e.g. ``"{:>10.5g}"``); the terminal shows LAMMPS's
        thermo_style, where a fix's values appear through its ``global_vector`` (f_ID[n]).
    label : str, optional
        Short display header (default: ``name``).
    unit : str
        Unit of the value, for the documentation of the file.
    """

    name: str
    fmt: str | None = None
    label: str | None = None
    unit: str = ""


@dataclass(frozen=True)
class Converged:
    """A per-atom field the stagger converges (the paper's w norm of eq 47, one per field).

    Parameters
    ----------
    field : str
        The per-atom field ``d_FIELD``.
    name : str
        Short name: the error column ``err_NAME`` of coupling.csv and the tolerance keyword
        ``tol_NAME`` of ``sinter/stagger`` (default: ``tol``).
    label : str, optional
        Terminal header of the error column (default ``err_NAME``).
    """

    field: str
    name: str
    label: str | None = None

    @property
    def column(self) -> str:
        return f"err_{self.name}"


@dataclass(frozen=True)
class PostField:
    """A per-atom field ``sinter post`` analyses (statistics per frame, a table and a figure).

    Parameters
    ----------
    field : str
        The per-atom field ``d_FIELD`` (a dump column).
    unit : str
        Its unit, for tables and figure labels.
    description : str
        What it is, for figure labels.
    """

    field: str
    unit: str = ""
    description: str = ""

    @property
    def column(self) -> str:
        return f"d_{self.field}"


@dataclass(frozen=True)
class Output:
    """A global output of a fix: a summary.json entry (``name``) with its unit.

    Parameters
    ----------
    name : str
        The summary.json key.
    unit : str
        Its unit (e.g. "J"); "" for dimensionless or counts.
    description : str
        One line for the docs and the summary.
    """

    name: str
    unit: str = ""
    description: str = ""


@dataclass(frozen=True)
class Global:
    """One element of a fix's global vector: f_ID[n] in LAMMPS, n its position in the fix's
    ``global_vector`` (from 1; f_ID alone is element 1). Intensive: never divided by the atom
    count (thermo_modify norm).

    Parameters
    ----------
    name : str
        The key of the fix's ``global_values`` (documented in docs/lammps_users.md).
    unit : str
        Its SI unit (e.g. "A"); "" for counts and ratios.
    description : str
        One line for the docs.
    """

    name: str
    unit: str = ""
    description: str = ""


class Context:
    """What a fix's hooks are handed inside a coupled run.

    Parameters
    ----------
    engine : coupler.engine.Engine
        The one gate to LAMMPS (per-atom data and fields, commands).
    settings : object
        The coupling settings (``sinter/stagger``): ``phi``, ``current``, ...
    dt : float
        The coupling window (s).
    iteration : int
        Stagger iteration K of this window (0 outside the iteration loop).
    graph : ContactGraph, optional
        The contact graph at the current positions, if already built.
    build_graph : callable
        ``build_graph() -> ContactGraph`` at the current positions (collective).
    last_graph : ContactGraph, optional
        The last graph built (outside the iteration loop: the one of the accepted state).
    note, warn : callable
        ``note(text)``: a message for the terminal (rank 0, unless --quiet) and the log;
        ``warn(text)``: a warning on stderr (rank 0).
    fixes : sequence of SinterFix, optional
        The run's sinter fixes, for :meth:`fix` (a fix that drives another, e.g. a power supply).
    """

    def __init__(self, engine, settings, dt: float, iteration: int, graph=None,
                 build_graph: Callable | None = None, last_graph=None,
                 note: Callable[[str], None] | None = None, warn: Callable[[str], None] | None = None,
                 fixes=()):
        self.engine = engine
        self.comm = engine.comm
        self.settings = settings
        self.dt = dt
        self.phi = getattr(settings, "phi", 0.5)
        self.iteration = iteration
        self.graph = graph
        self.last_graph = last_graph
        self._build_graph = build_graph
        self._note = note or (lambda text: None)
        self._warn = warn or (lambda text: None)
        self._fixes = tuple(fixes)

    @property
    def fixes(self) -> tuple:
        """The run's sinter fixes, in the stage order their hooks are called in."""
        return self._fixes

    def fix(self, fix_id: str):
        """The run's sinter fix with this ID, or None.

        Parameters
        ----------
        fix_id : str

        Returns
        -------
        SinterFix or None
        """
        return next((fx for fx in self._fixes if fx.id == fix_id), None)

    def build_graph(self):
        """The contact graph at the current positions (collective), kept as ``self.graph``.

        Returns
        -------
        ContactGraph
        """
        self.graph = self.last_graph = None   # the old graph's arrays go before the new ones come
        self.graph = self._build_graph()
        self.last_graph = self.graph
        return self.graph

    def note(self, text: str) -> None:
        """A message for the terminal and the log (rank 0; not with --quiet).

        Parameters
        ----------
        text : str
            One line.
        """
        self._note(text)

    def warn(self, text: str) -> None:
        """A warning on stderr (rank 0).

        Parameters
        ----------
        text : str
            One line.
        """
        self._warn(text)
