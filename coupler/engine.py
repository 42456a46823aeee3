"""The one adapter between the coupler and LAMMPS.

Everything in this project that talks to ``lammps.lammps`` goes through :class:`Engine`
(modelled on LAMMPS's own ``python/lammps/core.py``): a context manager over one LAMMPS
instance on an mpi4py communicator, LAMMPS errors turned into :class:`LammpsError` with
LAMMPS's message kept, numpy views of per-atom data limited to local atoms (ghosts on
request), per-atom custom fields by name, an exact checkpoint/restore of the dynamic state
keyed by atom tag, and the touching pairs from LAMMPS computes as numpy arrays.

Units are those of the script (the paper's scene uses ``units si``).
"""
from __future__ import annotations

import ctypes
import re
from dataclasses import dataclass, field

import numpy as np

# libmpi.so.12 of the mpich wheel lives in <prefix>/lib; importing mpi4py.MPI first loads it
# with RTLD_GLOBAL so that liblammps resolves against it (docs/design.md sec. 3).
from mpi4py import MPI  # noqa: E402  (order matters)
from coupler.errors import LammpsError  # noqa: E402
from coupler.field_comm import FIELD_COMM_FIX, FieldComm  # noqa: E402
from coupler.thermo_format import thermo_keyword  # noqa: E402
import lammps as _lammps  # noqa: E402
from lammps import (  # noqa: E402
    LMP_STYLE_ATOM,
    LMP_STYLE_GLOBAL,
    LMP_STYLE_LOCAL,
    LMP_TYPE_ARRAY,
    LMP_TYPE_SCALAR,
    LMP_TYPE_VECTOR,
    LMP_VAR_ATOM,
)

# Per-atom arrays the checkpoint saves: what the velocity-Verlet state of a granular
# system consists of (positions, velocities, angular velocities, forces, torques), and the image
# flags (a rolled-back periodic crossing would otherwise shift unwrapped positions: compute msd).
DYNAMIC_ARRAYS = ("x", "v", "omega", "f", "torque", "image")

CONTACT_PAIRS_COMPUTE = "sinter_contact_pairs"
CONTACT_DIST_COMPUTE = "sinter_contact_dist"
FIELDS_FIX = "sinter_fields"
# contact state the plugin keeps in C++ (fixes/plugin): the pair style's per-contact history
# fix, and every fix wall/gran/soften (wall history, a moving region's previous position).
# Both take `fix_modify ID checkpoint save|restore` (one saved copy, migrating with the atoms).
CONTACT_HISTORY_FIX = "SINTER_CONTACT_HISTORY"
_PLUGIN_WALL_FIX = re.compile(r"^\s*fix\s+(\S+)\s+\S+\s+wall/gran/soften(\s|$)")
_UNFIX = re.compile(r"^\s*unfix\s+(\S+)")
_THERMO_STYLE = re.compile(r"\s*thermo_(style|modify)\s")
_READ_RESTART = re.compile(r"^\s*read_restart\s")
#: f_NAME in a command (NAME may be empty: f_${id} names a fix only after substitution)
_FIX_NAME = re.compile(r"(?<![A-Za-z0-9_])f_([A-Za-z0-9_]*)")
#: a name that substitution may assemble from pieces: a substitution right after "f"/"f_" or
#: right before a name character or another substitution (``f${x}``, ``${a}heat``, ``${a}${b}``)
_ASSEMBLED = re.compile(r"(?<![A-Za-z0-9_])f_?\$|[})][A-Za-z0-9_$]|\$[A-Za-z0-9_][A-Za-z0-9_$]")


# thermo keywords LAMMPS evaluates only inside a run (timings)
_THERMO_RUN_ONLY = ("Elapsed", "Elaplong", "CPU", "T/CPU", "S/CPU", "CPULeft")


def _clean_lammps_message(text: str) -> str:
    """LAMMPS's error text without the 'ERROR:' prefix, source location and doc link."""
    first = text.strip().splitlines()[0] if text.strip() else "LAMMPS error"
    if first.startswith("ERROR on proc"):
        first = first.split(":", 1)[1] if ":" in first else first
    first = first.removeprefix("ERROR:").strip()
    if first.endswith(")") and " (src/" in first:
        first = first[: first.rindex(" (src/")]
    return first


@dataclass
class Checkpoint:
    """Dynamic state of every local atom at one instant, keyed by atom tag.

    ``arrays[name]`` holds the values of the atoms with tags ``tags`` (sorted), as copies.
    ``step`` and ``time`` are LAMMPS's ``ntimestep`` and simulated time (s), ``dt`` the
    mechanics time step (s).

    Parameters
    ----------
    step : int
        LAMMPS's ``ntimestep``.
    time : float
        Simulated time (s).
    dt : float
        The mechanics time step (s).
    tags : ndarray of int
        The local atoms' IDs, sorted.
    arrays : dict of str to ndarray
        Per-atom values (x, v, fields...) in the order of ``tags``, copies.
    serial : int
        Which checkpoint this is (the plugin's C++ contact state holds the latest only).
    fresh : bool
        Whether LAMMPS's set-up ran just before it was taken (``Engine.checkpoint(fresh=True)``),
        so that :meth:`Engine.restore` repeats that set-up.
    tallies : ndarray or None
        The pair style's energy and virial tallies of ``step`` (FieldComm.tallies), put back by
        :meth:`Engine.restore` so that a pass after it needs no set-up for a thermo line with pe
        or press; None when the plugin cannot say all the thermo reads.
    """

    step: int
    time: float
    dt: float
    tags: np.ndarray
    arrays: dict = field(default_factory=dict)
    serial: int = 0     # the plugin's C++ contact state holds the latest checkpoint only
    fresh: bool = False
    tallies: np.ndarray | None = None


@dataclass
class Contacts:
    """Touching particle pairs on this rank, as LAMMPS sees them (d < R_i + R_j).

    ``tag_i``/``tag_j`` are atom IDs, ``distance`` the centre distance (m). Under MPI with
    newton on, every cross-rank pair appears on exactly one rank.

    Parameters
    ----------
    tag_i, tag_j : ndarray of int
        Atom IDs of the two particles of each contact.
    distance : ndarray of float
        Centre distance |r_i - r_j| (m).
    """

    tag_i: np.ndarray
    tag_j: np.ndarray
    distance: np.ndarray

    def __len__(self) -> int:
        return len(self.distance)


class Engine:
    """One LAMMPS instance driven from Python.

    >>> with Engine(comm, log="out/log.lammps") as eng:       # doctest: +SKIP
    ...     eng.command("units si")
    ...     x = eng.atoms("x")        # (nlocal, 3) view, writes go to LAMMPS

    Parameters
    ----------
    comm : mpi4py.MPI.Comm, optional
        The ranks that run this LAMMPS; default COMM_WORLD.
    log : str, optional
        LAMMPS's log file (``-log``); None: no log.
    screen : bool
        Whether LAMMPS writes to the terminal (else ``-screen none``).
    args : sequence of str
        More LAMMPS command-line arguments.
    """

    def __init__(self, comm=None, log: str | None = None, screen: bool = False, args=()):
        self.comm = comm if comm is not None else MPI.COMM_WORLD
        cmdargs = ["-nocite", "-log", log or "none"]
        if not screen:
            cmdargs += ["-screen", "none"]
        cmdargs += list(args)
        self._lmp = _lammps.lammps(cmdargs=cmdargs, comm=self.comm)
        self._fields: list[str] = []
        self._layouts: dict = {}
        # views of per-atom arrays between LAMMPS commands (LAMMPS reallocates, migrates and
        # sorts atoms only inside one): dropped at every command, never kept during one (the
        # per-step callbacks run inside `run`)
        self._views: dict = {}
        self._arrays: dict = {}   # (name, ghosts) -> (data address, count, view), see atoms()
        self._state: dict = {}    # step, time, dt, nlocal, ... between two commands (_kept)
        self._extract_address = None
        self._commanding = 0
        self._contact_computes = False
        self._restored: Checkpoint | None = None
        self._plugin_walls: list[str] = []
        self._checkpoints = 0
        self._order_memo = None   # [local tags, their stable argsort, its inverse or None]: tag_order(), tag_rank()
        # what the commands so far could read of a fix's global values (fix_reference_possible)
        self._fix_names: set[str] = set()   # NAME of every f_NAME in a command
        self._assembled_names = False       # a command may assemble a name by substitution
        self._reference_answer = None
        self.note_references(" ".join(map(str, args)))   # -var NAME VALUE: a value may name f_ID
        # the coupled run's output gate (fixes/plugin/outputs.py OutputGate) while it is closed,
        # and the run's first and last step for LAMMPS's time-dependent fixes (run ... start/stop)
        self._gate = None
        # --log-windows: each pass ends with LAMMPS's statistics (``post yes``: the timing
        # breakdown and neighbour counts, printed only; the state after the pass is the same)
        self.pass_statistics = False
        self.run_bounds: tuple[int, int] | None = None
        # the thermo line needs energy or virial tallies (LAMMPS's default style: pe, press): a
        # run with pre no right after a restore fails in its set-up line (see run) unless the
        # restore put the checkpoint's tallies back (restore; fixes/plugin/sinter_tallies.cpp);
        # learnt at the first failure, forgotten when the script changes its thermo
        self._thermo_tallies = False
        self._tallies_void = False   # reset_timestep of a restore since the last set-up
        # set-ups run only because a pass after a restore needed the energy/virial tallies
        # (a thermo line with pe or press, and a checkpoint without saved tallies): counted
        self.setups_for_tallies = 0

    # ---- lifetime -------------------------------------------------------------------
    def __enter__(self) -> "Engine":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._lmp is not None:
            self._lmp.close()
            self._lmp = None

    @property
    def version(self) -> int:
        return self._lmp.version()

    @property
    def lammps_handle(self):
        """The C handle of this LAMMPS instance, for the plugin's C entry points (fixes/plugin
        BondForces: the bond list handed to the plugin's C++ fix without a LAMMPS command)."""
        return self._lmp.lmp

    # ---- commands -------------------------------------------------------------------
    def command(self, line: str) -> None:
        """Run one LAMMPS command (LAMMPS does its own ``${var}``/``$(expr)`` substitution).

        Parameters
        ----------
        line : str
            The command.

        Raises
        ------
        LammpsError
            LAMMPS reported an error; ``local`` if on this rank only (``error->one``,
            MPIAbortException): the other ranks do not know, the caller must stop every rank.
        """
        self._views.clear()
        self._state.clear()
        if "f_" in line or "$" in line:
            self.note_references(line)
        self._commanding += 1
        try:
            self._lmp.command(line)
        except _lammps.core.MPIAbortException as err:
            raise LammpsError(_clean_lammps_message(err.message), line, local=True) from None
        except Exception as err:  # the wheel raises a bare Exception with LAMMPS's text
            raise LammpsError(_clean_lammps_message(str(err)), line) from None
        finally:
            self._commanding -= 1
            self._views.clear()
            self._state.clear()
        if _READ_RESTART.match(line):
            self._settle_unrestored_pair_settings()
            self._state.clear()
        if _THERMO_STYLE.match(line):
            self._thermo_tallies = False
        if re.match(r"\s*(fix|unfix)\s", line):
            # a style given through a variable (``fix platen all ${contact_wall} ...``, as the
            # scenes do) is seen only after LAMMPS's substitution: without it such a wall's
            # history and a moving region's previous position were never checkpointed, and every
            # re-run of a window began with a wrong wall velocity (one step of it)
            line = self.expand(line)
        wall, unfix = _PLUGIN_WALL_FIX.match(line), _UNFIX.match(line)
        if wall and wall.group(1) not in self._plugin_walls:
            self._plugin_walls.append(wall.group(1))
        elif unfix and unfix.group(1) in self._plugin_walls:
            self._plugin_walls.remove(unfix.group(1))

    def note_references(self, line: str) -> None:
        """Keep what ``line`` could name of a fix's global values (see :meth:`fix_reference_possible`):
        every command does on its way to LAMMPS; a command the coupler carries out itself and
        LAMMPS evaluates later (fix print's text, a dump's columns) is noted by its caller.

        Parameters
        ----------
        line : str
            A command, as the script gives it.
        """
        self._fix_names.update(_FIX_NAME.findall(line))
        if "$" in line and _ASSEMBLED.search(line):
            self._assembled_names = True

    def fix_reference_possible(self, fix_ids) -> bool:
        """Whether any LAMMPS command given so far may read a global value of one of ``fix_ids``
        (f_ID, f_ID[n]) when LAMMPS evaluates it: a thermo keyword, a variable, fix print or
        ave/time, now or later (LAMMPS evaluates variables when used). Conservative: an ``f_NAME``
        with NAME a prefix of an ID (``f_${id}``: NAME empty; ``variable a string f_he``), or any
        command that may assemble a name from substituted pieces (``f${x}``, ``${a}heat``,
        ``${a}${b}``), counts as a possible reference.

        Parameters
        ----------
        fix_ids : iterable of str
            LAMMPS fix IDs.

        Returns
        -------
        bool
        """
        # the sets only grow: their sizes tell whether the answer can have changed
        key = (tuple(fix_ids), len(self._fix_names), self._assembled_names)
        if self._reference_answer is not None and self._reference_answer[0] == key:
            return self._reference_answer[1]
        possible = self._assembled_names or any(fix_id.startswith(name) for fix_id in key[0]
                                                for name in self._fix_names)
        self._reference_answer = (key, possible)
        return possible

    def _settle_unrestored_pair_settings(self) -> None:
        """Give pair granular a defined global cutoff after ``read_restart``.

        LAMMPS's PairGranular (22 Jul 2025) keeps ``pair_style granular [cutoff]`` out of the
        restart file and its constructor leaves that cutoff unset, so after ``read_restart`` the
        neighbour cutoff is whatever the heap held: a hang, a 16 GiB ``comm:buf_recv`` allocation
        or "box size << cutoff", depending on what was imported before (issue 18 CI failure).
        ``pair_style granular`` with the style already set runs only the style's ``settings()``:
        the cutoff from the particle sizes, LAMMPS's default, as in a script without a cutoff.
        A script that gave a cutoff re-issues ``pair_style granular CUTOFF`` after read_restart,
        as LAMMPS's documentation asks for settings restart files do not hold.
        """
        if self._lmp.extract_global("pair_style") == "granular":
            self._lmp.command("pair_style granular")

    def expand(self, line: str) -> str:
        """``line`` with LAMMPS's own substitution of ``$x``, ``${name}`` and ``$(expr)``, as
        LAMMPS does it for an input line (``lammps.expand``: quoted text stays as written,
        ``$(expr)`` is formatted as LAMMPS formats it).

        Parameters
        ----------
        line : str
            One command.

        Returns
        -------
        str

        Raises
        ------
        LammpsError
            An undefined variable or a bad expression (LAMMPS's message).
        """
        if "$" not in line:
            return line
        try:
            expanded = self._lmp.expand(line)
        except _lammps.core.MPIAbortException as err:
            raise LammpsError(_clean_lammps_message(err.message), line, local=True) from None
        except Exception as err:
            raise LammpsError(_clean_lammps_message(str(err)), line) from None
        return expanded if expanded is not None else ""

    def commands(self, lines) -> None:
        """Run LAMMPS commands in order.

        Parameters
        ----------
        lines : iterable of str
            The commands.
        """
        for line in lines:
            self.command(line)

    def run(self, nsteps: int, pre: bool = False, bounds: tuple[int, int] | None = None) -> None:
        """Advance the mechanics by ``nsteps`` steps without LAMMPS's set-up/tear-down
        (``pre yes`` when a setting changed that LAMMPS must re-initialise).

        Parameters
        ----------
        nsteps : int
            Mechanics steps of the current timestep.
        pre : bool
            LAMMPS's set-up before the steps (``pre yes``).
        bounds : (int, int), optional
            ``start`` and ``stop`` steps of the script's whole run (LAMMPS's ``run N start S
            stop T``): fixes that ramp a value over a run (fix nvt, deform, ...) see the
            script's run, not one coupling window.
        """
        if bounds is not None:
            self.run_bounds = bounds   # (the set-ups and thermo of this coupled run use them too)
        span = self._bounds()
        post = "yes" if self.pass_statistics else "no"
        if pre and self._gate is not None:
            # LAMMPS's set-up puts the gated fixes back into its lists: set up, close, then run
            self.setup()
            pre = False
        elif not pre and self._tallies_void and self._thermo_tallies:
            self.setups_for_tallies += 1
            self._setup_keeping_forces()   # what the failure below would lead to, without it
        try:
            self.command(f"run {int(nsteps)} pre {'yes' if pre else 'no'} post {post}{span}")
        except LammpsError as err:
            # after restore(), reset_timestep has voided LAMMPS's energy and virial tallies: a
            # run with pre no fails in its set-up thermo line (before any step) when thermo
            # prints pe or press and the checkpoint kept no tallies (a KSpace, bonded styles, a
            # fix's energy or virial in the thermo, a compute pair: Checkpoint.tallies None)
            if pre or self._restored is None or "was not tallied on needed timestep" not in str(err):
                raise
            self._thermo_tallies = True
            self.setups_for_tallies += 1
            self._setup_keeping_forces()
            self.command(f"run {int(nsteps)} pre no post {post}{span}")
        self._restored = None
        self._tallies_void = False

    def _bounds(self) -> str:
        """`` start S stop E`` inside a coupled run (the script's run's, ``run_bounds``): LAMMPS's
        time-dependent fixes (fix vector's storage, ramps) then see one run from S to E, as under
        ``lmp``, not one run per pass."""
        if self.run_bounds is None:
            return ""
        first, last = self.run_bounds
        if self.step < first or self.step > last:
            return ""
        return f" start {first} stop {last}"

    def setup(self) -> None:
        """LAMMPS's set-up (``run 0 pre yes post no``); a closed output gate is closed again."""
        self.command(f"run 0 pre yes post no{self._bounds()}")
        self._tallies_void = False
        if self._gate is not None:
            self._gate.close()

    def gate(self, gate) -> None:
        """Keep the output gate's fixes out of LAMMPS from now on (``gate.close()``, again after
        every set-up), or, with None, let them in for good.

        Parameters
        ----------
        gate : fixes.plugin.outputs.OutputGate or None
            None: LAMMPS's set-ups leave its lists as they are (the caller opened the gate).
        """
        if gate is not None:
            gate.close()
        self._gate = gate

    def thermo_now(self) -> dict:
        """The thermo_style's values of the current state, as LAMMPS's header names them.

        LAMMPS computed its thermo at this step (the last step of every run, and every set-up):
        its header and value types are taken from there (``last_thermo``), the values are
        evaluated now, keyword by keyword (``get_thermo`` for LAMMPS's keywords, an equal-style
        expression for c_, f_ and v_ ones), so that global outputs written since (f_ID of the
        sinter fixes) are current. Collective.

        Returns
        -------
        dict
            Header -> value (int for LAMMPS's integer keywords).
        """
        last = self._lmp.last_thermo() or {}
        out = {}
        for header, previous in last.items():
            if header.startswith(("c_", "f_", "v_")):
                self.command(f"variable sinter_thermo equal {header}")
                try:
                    value = self._lmp.extract_variable("sinter_thermo")
                except Exception as err:
                    raise LammpsError(_clean_lammps_message(str(err)), f"thermo {header}") from None
            elif header in ("Elapsed", "Elaplong") and self.run_bounds is not None:
                value = self.step - self.run_bounds[0]   # steps since the coupled run began
            elif header in _THERMO_RUN_ONLY:
                value = previous   # timings: LAMMPS's own, of the last pass
            else:
                value = self._lmp.get_thermo(thermo_keyword(header))
            out[header] = int(value) if isinstance(previous, int) else float(value)
        if any(h.startswith(("c_", "f_", "v_")) for h in last):
            self.command("variable sinter_thermo delete")
        return out

    # ---- global state ---------------------------------------------------------------
    def _kept(self, name: str, read):
        """A scalar of LAMMPS's state, read once between two LAMMPS commands (only a command
        changes it; never kept during one: the per-step callbacks run inside `run`)."""
        value = self._state.get(name)
        if value is None:
            value = read()
            if not self._commanding:
                self._state[name] = value
        return value

    @property
    def step(self) -> int:
        return self._kept("step", lambda: int(self._lmp.extract_global("ntimestep")))

    @property
    def time(self) -> float:
        """Simulated time (s) at the current step."""
        return self._kept("time", lambda: float(self._lmp.extract_global("atime")) + (
            self.step - int(self._lmp.extract_global("atimestep"))
        ) * self.dt)

    def force_timeout(self) -> None:
        """Stop the LAMMPS run in progress after its current step (LAMMPS's own timeout flag;
        safe to call from another thread, which is what it is for)."""
        if self._lmp is not None:
            self._lmp.force_timeout()

    def anchor_time(self) -> None:
        """``reset_timestep STEP time TIME`` at the current step and time: LAMMPS then counts
        time from here (its atimestep = this step), which a restart file reproduces exactly."""
        self.command(f"reset_timestep {self.step} time {self.time!r}")

    @property
    def unit_style(self) -> str:
        """LAMMPS's unit style (``units`` command, or the restart file's; default lj)."""
        return str(self._lmp.extract_global("units"))

    @property
    def dt(self) -> float:
        return self._kept("dt", lambda: float(self._lmp.extract_global("dt")))

    @property
    def nlocal(self) -> int:
        return self._kept("nlocal", lambda: int(self._lmp.extract_setting("nlocal")))

    @property
    def nghost(self) -> int:
        return self._kept("nghost", lambda: int(self._lmp.extract_setting("nghost")))

    @property
    def natoms(self) -> int:
        return self._kept("natoms", lambda: int(self._lmp.get_natoms()))

    def has_group(self, name: str) -> bool:
        """Whether a LAMMPS group exists.

        Parameters
        ----------
        name : str
            The group ID.

        Returns
        -------
        bool
        """
        return name in self._lmp.available_ids("group")

    @property
    def ntypes(self) -> int:
        return int(self._lmp.extract_global("ntypes"))

    def has_box(self) -> bool:
        """Whether the simulation box exists (``create_box``/``read_data`` ran).

        Returns
        -------
        bool
        """
        return bool(self._lmp.extract_setting("box_exist"))

    def variable(self, name: str) -> str | float | None:
        """Value of an equal- or string-style LAMMPS variable (None if it does not exist).

        Existence is checked first: a failed look-up would leave LAMMPS's error flag set and
        make the next command fail.

        Parameters
        ----------
        name : str
            The variable's name.

        Returns
        -------
        str, float or None
        """
        if not self._lmp.has_id("variable", name):   # (available_ids lists every variable: slower)
            return None
        try:
            return self._lmp.extract_variable(name)
        except Exception as err:
            raise LammpsError(_clean_lammps_message(str(err))) from None

    def evaluate(self, expression: str) -> float:
        """Evaluate a LAMMPS equal-style expression (the contents of ``$(...)``).

        Parameters
        ----------
        expression : str
            An equal-style expression.

        Returns
        -------
        float
        """
        self.command(f'variable sinter_eval equal "{expression}"')
        try:
            value = self._lmp.extract_variable("sinter_eval")
        except Exception as err:
            raise LammpsError(_clean_lammps_message(str(err))) from None
        finally:
            self.command("variable sinter_eval delete")
        return float(value)

    def box(self) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float], tuple[bool, bool, bool]]:
        """The simulation box.

        Returns
        -------
        lo, hi : ndarray
            Box corners (3,), in the script's length unit.
        tilt : tuple of float
            Tilt factors xy, yz, xz (0 for an orthogonal box).
        periodic : tuple of bool
            Periodicity per dimension.
        """
        boxlo, boxhi, xy, yz, xz, periodicity, _ = self._lmp.extract_box()
        return (np.array(boxlo, dtype=float), np.array(boxhi, dtype=float), (xy, yz, xz),
                tuple(bool(p) for p in periodicity))

    def group_mask(self, group: str) -> np.ndarray:
        """Membership of the local atoms in ``group`` (bool, nlocal), from LAMMPS's ``gmask()``
        atom-style variable. Collective (every rank evaluates the variable).

        Parameters
        ----------
        group : str
            A LAMMPS group ID.

        Returns
        -------
        ndarray of bool
        """
        name = "sinter_group_mask"
        self.command(f"variable {name} atom gmask({group})")
        try:
            mask = np.array(self._lmp.numpy.extract_variable(name, group="all", vartype=LMP_VAR_ATOM))
        finally:
            self.command(f"variable {name} delete")
        return mask[: self.nlocal] != 0.0

    def style_present(self, category: str, style: str) -> bool:
        """Whether this LAMMPS has a style.

        Parameters
        ----------
        category : str
            e.g. ``pair``, ``fix``.
        style : str
            The style name.

        Returns
        -------
        bool
        """
        return bool(self._lmp.has_style(category, style))

    def global_fix_vector(self, fix_id: str, index: int) -> float:
        """One element of a fix's global vector (f_ID[k]).

        Parameters
        ----------
        fix_id : str
            The fix.
        index : int
            0-based element.

        Returns
        -------
        float
        """
        return float(self._lmp.extract_fix(fix_id, LMP_STYLE_GLOBAL, LMP_TYPE_VECTOR, index))

    def global_compute_scalar(self, compute_id: str) -> float:
        """A compute's global scalar (c_ID).

        Parameters
        ----------
        compute_id : str
            The compute.

        Returns
        -------
        float
        """
        return float(self._lmp.extract_compute(compute_id, LMP_STYLE_GLOBAL, LMP_TYPE_SCALAR))

    # ---- per-atom data --------------------------------------------------------------
    def atoms(self, name: str, ghosts: bool = False) -> np.ndarray:
        """numpy view of a per-atom property (x, v, omega, f, torque, radius, rmass,
        type, id, or a custom ``d_NAME``/``i_NAME``), local atoms only unless ``ghosts``.

        Parameters
        ----------
        name : str
            The property.
        ghosts : bool
            Include ghost atoms (after the local ones).

        Returns
        -------
        ndarray
            A view into LAMMPS's memory: writes go to LAMMPS; valid until LAMMPS reallocates.
        """
        view = self._views.get((name, ghosts))
        if view is not None:
            return view
        # a property's data type and width never change: look them up once (the per-step
        # callbacks call this often); the pointer is fetched after every command (LAMMPS reallocates)
        layout = self._layouts.get(name)
        if layout is None:
            arr = self._lmp.numpy.extract_atom(name)
            if arr is None:
                raise KeyError(f"LAMMPS has no per-atom property '{name}'")
            layout = self._layouts[name] = (self._lmp.extract_atom_datatype(name),
                                            1 if arr.ndim == 1 else arr.shape[1])
        n = self.nlocal + (self.nghost if ghosts else 0)
        dtype, width = layout
        # LAMMPS keeps an array where it is until it grows it: a view made after an earlier
        # command is valid again when the data (first row) and the count are the same
        address = self._data_address(name, width)
        known = self._arrays.get((name, ghosts))
        if known is not None and known[0] == address and known[1] == n:
            arr = known[2]
        else:
            arr = self._lmp.numpy.extract_atom(name, dtype, nelem=n, dim=width)
            if arr is None:
                raise KeyError(f"LAMMPS has no per-atom property '{name}'")
            self._arrays[(name, ghosts)] = (address, n, arr)
        if not self._commanding:
            self._views[(name, ghosts)] = arr
        return arr

    def _data_address(self, name: str, width: int) -> int | None:
        """Where the data of per-atom property ``name`` starts (its first row for an array)."""
        if self._extract_address is None:
            # an own function object: the lammps module sets the shared one's restype per call
            self._extract_address = self._lmp.lib["lammps_extract_atom"]
            self._extract_address.restype = ctypes.c_void_p
            self._extract_address.argtypes = [ctypes.c_void_p, ctypes.c_char_p]
        pointer = self._extract_address(self._lmp.lmp, name.encode())
        if pointer and width > 1:
            pointer = ctypes.cast(pointer, ctypes.POINTER(ctypes.c_void_p))[0]
        return pointer

    def tags(self) -> np.ndarray:
        """Atom IDs of the local atoms (a view).

        Returns
        -------
        ndarray of int
        """
        return self.atoms("id")

    def tag_order(self) -> np.ndarray:
        """The stable argsort of the local atoms' tags (``tags()[order]`` is sorted), kept while
        LAMMPS keeps its local order: between two passes it reorders atoms only when it sorts or
        migrates them, so the checkpoint, the restore and the mechanics-input fingerprint of a
        window share one sort (a read-only array: do not write to it).

        Returns
        -------
        ndarray of int
        """
        tags = self.tags()
        memo = self._order_memo
        if memo is None or len(memo[0]) != len(tags) or not np.array_equal(memo[0], tags):
            order = np.argsort(tags, kind="stable")
            order.flags.writeable = False
            memo = self._order_memo = [tags.copy(), order, None]
        return memo[1]

    def tag_rank(self) -> np.ndarray:
        """Each local atom's position among the sorted local tags (the inverse of
        :meth:`tag_order`; what ``np.searchsorted(sorted_tags, tags)`` gives for unique tags),
        kept with it (a read-only array).

        Returns
        -------
        ndarray of int
        """
        order = self.tag_order()
        memo = self._order_memo
        if memo[2] is None:
            inverse = np.empty_like(order)
            inverse[order] = np.arange(len(order))
            inverse.flags.writeable = False
            memo[2] = inverse
        return memo[2]

    def fix_per_atom_array(self, fix_id: str) -> np.ndarray:
        """Per-atom array of a fix (e.g. ``fix wall/gran ... contacts``), local atoms.

        Parameters
        ----------
        fix_id : str
            The fix.

        Returns
        -------
        ndarray
            (nlocal, columns) view.
        """
        arr = self._lmp.numpy.extract_fix(fix_id, LMP_STYLE_ATOM, LMP_TYPE_ARRAY)
        return arr[: self.nlocal]

    def add_fields(self, names) -> None:
        """Create per-atom double fields ``d_NAME`` (``fix property/atom ... ghost yes``),
        so dumps, ``compute reduce``, thermo, migration and restarts see them.

        Parameters
        ----------
        names : iterable of str
            Field names NAME (created once; existing ones are skipped).
        """
        new = [n for n in names if n not in self._fields]
        if not new:
            return
        self._fields += new
        fix_id = f"{FIELDS_FIX}_{len(self._fields)}"
        self.command(f"fix {fix_id} all property/atom {' '.join('d_' + n for n in new)} ghost yes")

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(self._fields)

    def field(self, name: str, ghosts: bool = False) -> np.ndarray:
        """numpy view of the per-atom field ``d_NAME`` (local atoms unless ``ghosts``).

        Parameters
        ----------
        name : str
            The field NAME of ``d_NAME``.
        ghosts : bool
            Include ghost atoms.

        Returns
        -------
        ndarray
        """
        return self.atoms("d_" + name, ghosts=ghosts)

    # ---- checkpoint / restore -------------------------------------------------------
    def checkpoint(self, extra_fields=(), fresh: bool = False) -> Checkpoint:
        """Copy the dynamic state of the local atoms, keyed by tag (see DYNAMIC_ARRAYS).

        ``fresh``: run LAMMPS's set-up first (``run 0 pre yes post no``: atoms sorted,
        neighbour lists built from these positions); :meth:`restore` repeats that set-up, so
        a re-run repeats the window bitwise even when LAMMPS re-neighbours inside it. Without
        it, a re-run is bitwise only while LAMMPS keeps its neighbour list (short windows);
        else it differs by round-off (summation order).

        Parameters
        ----------
        extra_fields : iterable of str
            Further per-atom fields to save.
        fresh : bool
            Run LAMMPS's set-up first (see above).

        Returns
        -------
        Checkpoint
        """
        if fresh:
            self.setup()
        tags = self.tags()
        order = self.tag_order()
        self._checkpoints += 1
        # indexing by ``order`` copies already (a second .copy() was a transient of the whole state)
        cp = Checkpoint(step=self.step, time=self.time, dt=self.dt, tags=tags[order], fresh=fresh,
                        serial=self._checkpoints)
        for name in DYNAMIC_ARRAYS:
            cp.arrays[name] = self.atoms(name)[order]
        for name in tuple(self._fields) + tuple(extra_fields):
            cp.arrays["d_" + name] = self.field(name)[order]
        self._contact_state("save")
        comm = getattr(self, "_field_comm", None)
        cp.tallies = comm.tallies() if comm is not None else None
        return cp

    def _contact_state_fixes(self) -> list[str]:
        """IDs of the plugin fixes holding contact state (collective-safe: same on all ranks)."""
        ids = [CONTACT_HISTORY_FIX] if self._lmp.has_id("fix", CONTACT_HISTORY_FIX) else []
        return ids + [fid for fid in self._plugin_walls if self._lmp.has_id("fix", fid)]

    def _contact_state(self, action: str) -> None:
        ids = self._contact_state_fixes()
        comm = getattr(self, "_field_comm", None)
        if comm is not None and ids:
            # the plugin loaded: its fixes' own fix_modify code, without a command per fix
            comm.contact_state(action, ids)
            return
        for fix_id in ids:
            self.command(f"fix_modify {fix_id} checkpoint {action}")

    def restore(self, cp: Checkpoint, fields: bool = True) -> None:
        """Put the state of ``cp`` back, exactly, and reset step and time (the per-atom
        custom fields too, unless ``fields`` is False). Collective.

        When an atom changed rank since the checkpoint (or ``cp`` is fresh) LAMMPS's set-up
        runs here, keeping the saved forces (see :meth:`_setup_keeping_forces`); else the
        checkpoint's energy and virial tallies are put back (``Checkpoint.tallies``), so that a
        thermo line with pe or press needs no set-up either. The next run needs no ``pre yes``
        on account of the restore.

        Parameters
        ----------
        cp : Checkpoint
            What :meth:`checkpoint` returned.
        fields : bool
            Whether the per-atom fields are restored too.
        """
        if cp.serial != self._checkpoints:
            raise RuntimeError(f"restore of checkpoint {cp.serial}: the plugin's contact history "
                               f"holds checkpoint {self._checkpoints} only")
        moved = self._put_back(cp, fields)
        self.command(f"reset_timestep {cp.step} time {cp.time!r}")
        self._tallies_void = True
        if self.dt != cp.dt:
            self.command(f"timestep {cp.dt!r}")
        self._restored = cp
        if moved or cp.fresh:
            self._setup_keeping_forces()
        else:
            # the plugin keeps the restored per-atom history as the state until its pair style
            # next evaluates forces, so a neighbour-list rebuild at the re-run's first step
            # (positions moved back) loses no contact of the checkpoint
            self._contact_state("restore")
            comm = getattr(self, "_field_comm", None)
            if cp.tallies is not None and comm is not None and comm.tallies(cp.tallies) is not None:
                # the step's energy and virial tallies are the checkpoint's again: a run with
                # pre no computes the thermo line of this step (fixes/plugin/sinter_tallies.cpp)
                self._tallies_void = False

    def _put_back(self, cp: Checkpoint, fields: bool = True, names=None) -> bool:
        """Write ``cp``'s arrays (all, or ``names``) to the atoms by tag; True if atoms moved rank."""
        wanted = [n for n in cp.arrays if (names is None or n in names) and (fields or not n.startswith("d_"))]
        tags = self.tags()
        same_here = len(tags) == len(cp.tags) and np.array_equal(tags[self.tag_order()], cp.tags)
        same = self.comm.allreduce(bool(same_here), op=MPI.LAND) if self.comm.Get_size() > 1 else same_here
        if same:
            # the checkpoint's tags are sorted and unique: atom k's row there is its rank among them
            index = self.tag_rank()
            for name in wanted:
                self.atoms(name)[...] = cp.arrays[name][index]
            return False
        # atoms migrated: only the moved atoms' rows travel (rank-local, _moved_rows)
        here = np.isin(tags, cp.tags, assume_unique=True)
        departed = ~np.isin(cp.tags, tags, assume_unique=True)
        rows, found = _moved_rows(self.comm, cp.tags[departed], tags[~here],
                                  [cp.arrays[n][departed] for n in wanted])
        missing = self.comm.allreduce(int(np.count_nonzero(~found)))
        if missing:
            raise KeyError(f"restore: {missing} atoms have no saved values in the checkpoint")
        index = np.searchsorted(cp.tags, tags[here])
        for name, arrived in zip(wanted, rows):
            target = self.atoms(name)
            target[here] = cp.arrays[name][index]
            target[~here] = arrived
        return True

    def setup_keeping(self, cp: Checkpoint, names=("f", "torque")) -> None:
        """LAMMPS's set-up (``run 0 pre yes``: migration, neighbour lists, sorting), then the
        arrays ``names`` of ``cp`` put back by tag (see :meth:`_setup_keeping_forces`). Collective.

        Parameters
        ----------
        cp : Checkpoint
            Where the kept arrays come from.
        names : tuple of str
            The arrays put back.
        """
        self.setup()
        self._put_back(cp, names=names)
        self.restore_contact_state()

    def restore_contact_state(self) -> None:
        """The plugin's contact history (and moving regions' previous positions) as saved by the
        latest checkpoint, or as read from the restart file: called after a set-up, whose force
        evaluation may have Coulomb-rescaled a history once more. Collective."""
        self._contact_state("restore")

    def set_by_tag(self, tags: np.ndarray, arrays: dict) -> None:
        """Write per-atom values given for all atoms, sorted by ``tags`` (every rank holds the
        same global arrays), to the local atoms. Tags missing from ``tags`` are an error.

        Parameters
        ----------
        tags : ndarray
            Sorted atom IDs of the values.
        arrays : dict
            Property name -> values in ``tags`` order.
        """
        local = self.tags()
        index = np.searchsorted(tags, local)
        if len(local) and (index.max() >= len(tags) or not np.array_equal(tags[index], local)):
            raise KeyError("atoms without saved values")
        for name, values in arrays.items():
            self.atoms(name)[...] = values[index]

    def _setup_keeping_forces(self) -> None:
        """LAMMPS's set-up after a restore: it migrates atoms to their owners, rebuilds the
        neighbour lists and tallies energy and virial. It also recomputes f and torque, with
        the velocity-dependent terms (damping, friction, drag) at the full-step velocity, while
        the checkpoint holds velocity-Verlet's forces of the half-step velocity: put those back."""
        self.setup()
        self._put_back(self._restored, names=("f", "torque"))
        # after the set-up, whose force evaluation may have Coulomb-rescaled a history
        self._contact_state("restore")

    # ---- contacts -------------------------------------------------------------------
    def define_contact_computes(self) -> None:
        """Create the computes behind :meth:`contacts`. LAMMPS initialises a compute at the
        next run's set-up, and invoking it before that crashes, so this must precede a run."""
        if not self._contact_computes:
            self.command(f"compute {CONTACT_PAIRS_COMPUTE} all property/local patom1 patom2 cutoff radius")
            self.command(f"compute {CONTACT_DIST_COMPUTE} all pair/local dist cutoff radius")
            self._contact_computes = True

    def contacts(self) -> Contacts:
        """Touching pairs (d < R_i + R_j) on this rank from ``compute property/local``
        and ``compute pair/local`` (C++ speed; works with any pair style that has single()).
        :meth:`define_contact_computes` and a run since then must come first.

        Returns
        -------
        Contacts
        """
        if not self._contact_computes:
            raise RuntimeError("contacts() before define_contact_computes() and a run")
        pairs = self._lmp.numpy.extract_compute(CONTACT_PAIRS_COMPUTE, LMP_STYLE_LOCAL, LMP_TYPE_ARRAY)
        dist = self._lmp.numpy.extract_compute(CONTACT_DIST_COMPUTE, LMP_STYLE_LOCAL, LMP_TYPE_VECTOR)
        if pairs is None or dist is None or len(np.atleast_1d(dist)) == 0:
            empty = np.zeros(0, dtype=np.int64)
            return Contacts(empty, empty.copy(), np.zeros(0))
        pairs = np.asarray(pairs).reshape(-1, 2)
        return Contacts(pairs[:, 0].astype(np.int64), pairs[:, 1].astype(np.int64),
                        np.array(dist, dtype=float).reshape(-1))

    def field_comm(self, library) -> "FieldComm":
        """LAMMPS's ghost communication of a per-atom vector, for the distributed field solves
        (the plugin's fix SINTER/COMM, created at the first call).

        Parameters
        ----------
        library : callable
            ``library() -> str``: the plugin library's path, loaded into LAMMPS (``plugin load``);
            called at the first call only.

        Returns
        -------
        FieldComm
        """
        if getattr(self, "_field_comm", None) is None:
            path = str(library())
            self.command(f"fix {FIELD_COMM_FIX} all SINTER/COMM")
            self._field_comm = FieldComm(self._lmp.lmp, path)
            self._field_comm.reductions = 0        # MPI reductions of the field solves (calls)
            self._field_comm.reduced_values = 0    # doubles reduced
        return self._field_comm

    def neighbor_state(self) -> int | None:
        """This rank's neighbour-state fingerprint (FieldComm.neighbor_state), or None when the
        plugin's field communication is not set up or the pair style has no list of its own.
        Two passes started from the same restored checkpoint, with equal fingerprints and equal
        inputs from the sinter fixes, evolve bitwise alike (coupler/coupling/loop.py).

        Returns
        -------
        int or None
        """
        comm = getattr(self, "_field_comm", None)
        return None if comm is None else comm.neighbor_state()

    @property
    def has_neighbor_state(self) -> bool:
        """Whether :meth:`neighbor_state` can answer (the plugin's field communication is set up;
        it still answers None for a pair style without a list of its own)."""
        return getattr(self, "_field_comm", None) is not None

    # ---- fix external ---------------------------------------------------------------
    def set_external_callback(self, fix_id: str, callback) -> None:
        """``callback(ntimestep, nlocal, tag, x, fext)``: called every step of ``fix ID
        all external pf/callback 1 1``; it must overwrite ``fext`` (LAMMPS never zeroes it).

        Parameters
        ----------
        fix_id : str
            The ``fix external`` ID.
        callback : callable
            ``callback(ntimestep, nlocal, tag, x, fext)``.
        """
        self._lmp.set_fix_external_callback(fix_id, lambda _c, step, n, tag, x, f: callback(step, n, tag, x, f))


def _moved_rows(comm, sent_tags: np.ndarray, wanted_tags: np.ndarray, sent_arrays: list) -> tuple[list, np.ndarray]:
    """The checkpoint rows of atoms that changed rank, exchanged through a rendezvous rank
    (tag mod ranks), so a rank sends and receives only moved atoms' rows: the checkpoint owner
    does not know the new owner, nor the new owner the old one, but both know the tag.
    Collective: the same four all-to-all calls on every rank (two of counts, two of bytes);
    rows travel as raw bytes, so the restore stays bitwise exact.

    Parameters
    ----------
    comm : mpi4py.MPI.Comm
        The ranks of the run.
    sent_tags : ndarray of int
        Tags this rank saved but no longer owns.
    wanted_tags : ndarray of int
        Tags this rank owns but did not save.
    sent_arrays : list of ndarray
        Per saved property, the rows of ``sent_tags``.

    Returns
    -------
    rows : list of ndarray
        Per property, the rows of ``wanted_tags`` (in that order).
    found : ndarray of bool
        Which of ``wanted_tags`` some rank had saved.
    """
    ranks = comm.Get_size()
    shapes = [(a.dtype, a.shape[1:]) for a in sent_arrays]
    widths = [int(np.prod(shape, dtype=np.int64)) * dtype.itemsize for dtype, shape in shapes]
    tag_bytes = np.dtype(np.int64).itemsize

    def records(tags, arrays):
        # one byte record per atom: tag, then every property's bytes
        parts = [np.ascontiguousarray(tags, dtype=np.int64).view(np.uint8).reshape(len(tags), tag_bytes)]
        parts += [np.ascontiguousarray(a).view(np.uint8).reshape(len(tags), w) for a, w in zip(arrays, widths)]
        return np.concatenate(parts, axis=1)

    def all_to_all(blocks: np.ndarray, destination: np.ndarray, width: int):
        order = np.argsort(destination, kind="stable")
        counts = np.bincount(destination, minlength=ranks).astype(np.int64) * width
        received = np.empty(ranks, dtype=np.int64)
        comm.Alltoall(counts, received)
        out = np.empty(int(received.sum()), dtype=np.uint8)
        send = np.ascontiguousarray(blocks[order]).reshape(-1)
        comm.Alltoallv([send, (counts, _offsets(counts)), MPI.BYTE],
                       [out, (received, _offsets(received)), MPI.BYTE])
        source = np.repeat(np.arange(ranks), received // width) if width else np.empty(0, np.int64)
        return out.reshape(-1, width), source

    width = tag_bytes + sum(widths)
    # 1: departed rows and wanted tags (a zero-width row marks a request) to the rendezvous rank
    offered = records(sent_tags, sent_arrays)
    request = np.ascontiguousarray(wanted_tags, dtype=np.int64).view(np.uint8).reshape(-1, tag_bytes)
    marked = np.concatenate([np.zeros((len(offered), 1), np.uint8), offered], axis=1)
    asked = np.concatenate([np.ones((len(request), 1), np.uint8), request,
                            np.zeros((len(request), width - tag_bytes), np.uint8)], axis=1)
    both = np.concatenate([marked, asked])
    tags_of_both = np.concatenate([sent_tags, wanted_tags]).astype(np.int64)
    got, source = all_to_all(both, (tags_of_both % ranks).astype(np.int64), width + 1)
    is_request = got[:, 0] == 1
    got_tags = np.ascontiguousarray(got[:, 1:1 + tag_bytes]).view(np.int64).reshape(-1)
    held, held_tags = got[~is_request, 1:], got_tags[~is_request]
    order = np.argsort(held_tags)
    held, held_tags = held[order], held_tags[order]
    asked_tags, askers = got_tags[is_request], source[is_request]
    at = np.minimum(np.searchsorted(held_tags, asked_tags), max(len(held_tags) - 1, 0))
    match = (at < len(held_tags)) & (held_tags[at] == asked_tags) if len(held_tags) else \
        np.zeros(len(asked_tags), dtype=bool)
    # 2: the matched rows to the ranks that asked
    back, _ = all_to_all(held[at[match]], askers[match].astype(np.int64), width)
    back_tags = np.ascontiguousarray(back[:, :tag_bytes]).view(np.int64).reshape(-1)
    order = np.argsort(back_tags)
    back, back_tags = back[order], back_tags[order]
    at = np.minimum(np.searchsorted(back_tags, wanted_tags), max(len(back_tags) - 1, 0))
    found = (back_tags[at] == wanted_tags) if len(back_tags) else np.zeros(len(wanted_tags), dtype=bool)
    rows, start = [], tag_bytes
    for (dtype, shape), w in zip(shapes, widths):
        column = np.ascontiguousarray(back[at, start:start + w]) if len(back_tags) else \
            np.zeros((len(wanted_tags), w), np.uint8)
        rows.append(column.view(dtype).reshape((len(wanted_tags),) + shape))
        start += w
    return rows, found


def _offsets(counts: np.ndarray) -> np.ndarray:
    """Displacements of consecutive blocks of ``counts``."""
    return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
