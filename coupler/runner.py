"""``sinter run SCRIPT``: run a LAMMPS input script, with the project's commands.

Order of operations (visible here, in :meth:`Runner.execute`):

1. read the whole script (literal includes expanded) and parse every ``sinter`` line, so
   bad input stops before anything runs and the active effects are known before step 0;
2. create the run folder and start LAMMPS in it (outputs land there; inputs named in the
   script resolve against the script's own folder);
3. run the script command by command: plain LAMMPS commands go to LAMMPS unchanged; the
   runner handles ``include``, ``label``/``jump``/``next``, the ``sinter`` commands, and --
   when coupled effects are present -- ``run``, which the stagger takes over;
4. write summary.json (always, also on failure) and coupling.csv (coupled runs).

Every rank executes the same commands in the same order; only rank 0 prints or writes.
"""
from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

from mpi4py import MPI

from coupler.engine import Engine
from coupler.errors import LammpsError, NumericalFailure, ScriptError
from coupler import resume as resuming
from coupler.restart import DEFAULT_CHECKPOINT
from coupler.run_folder import claim_run_folder
from coupler.signals import SignalWatch
from coupler.interpreter import Interpreter
from coupler.output import CouplingLog, write_json_atomic
from coupler.thermo_format import ThermoFormat
from coupler.readahead import ReadAhead, Scene


class Interrupted(Exception):
    """SIGINT or SIGTERM arrived; ``saved`` tells where the last accepted state went.

    Parameters
    ----------
    signum : int
        The signal number.
    saved : str
        Where the last accepted state was written ("" if nowhere).
    """

    def __init__(self, signum: int, saved: str = ""):
        self.signum, self.saved = signum, saved
        super().__init__(signum)


class Runner(ReadAhead, Interpreter):
    """One ``sinter run``: its lifecycle (LAMMPS, summary.json, exit status); the read-ahead
    (coupler/readahead.py), the interpreter (coupler/interpreter.py), the run folder
    (coupler/run_folder.py), signals (coupler/signals.py) and resuming (coupler/resume.py) are
    its parts.

    Parameters
    ----------
    script : Path
        The input script.
    out_dir : Path, optional
        The run folder (default runs/<script name>/).
    variables : sequence of [NAME, VALUE, ...]
        ``-var`` values.
    comm : mpi4py communicator, optional
    quiet, progress : bool
        Terminal output; ``progress`` None: a bar on a terminal, lines in a batch job.
    progress_interval : float
        Wall seconds between the progress lines of a batch job (default 30).
    force, resume, checkpoint_every
        Run-folder policy, ``--resume`` and ``--checkpoint DT``.
    log_file : str or None
        LAMMPS's log file in the run folder (lmp's ``-log FILE``; None: ``-log none``).
    screen_file : str, optional
        lmp's ``-screen FILE``: LAMMPS's screen output goes to this file (in the run folder).
    lammps_args : sequence of str
        More lmp switches for LAMMPS itself (``-echo``, ``-sf``, ``-pk``).
    log_windows : bool
        ``--log-windows``: LAMMPS's own output of every stagger pass into log.windows.lammps.
    """

    def __init__(self, script: Path, out_dir: Path | None = None, variables=(), comm=None,
                 quiet: bool = False, progress: bool | None = None, force: bool = False,
                 resume: bool | str | None = None, checkpoint_every: float | None = None,
                 log_file: str | None = "log.lammps", screen_file: str | None = None, lammps_args=(),
                 progress_interval: float = 30.0, log_windows: bool = False):
        self.script = Path(script)
        self.launch_dir = os.getcwd()
        self.out_dir = Path(out_dir) if out_dir else Path("runs") / self.script.name.removeprefix("in.")
        self.variables = [list(v) for v in variables]
        self.comm = comm if comm is not None else MPI.COMM_WORLD
        self.rank = self.comm.Get_rank()
        self.quiet = quiet
        self.progress = (not quiet) if progress is None else progress
        self.progress_interval = progress_interval
        from coupler.terminal import Progress

        self.progress_meter = Progress(None, False)   # the real one once the script is read
        self.script_runs = None        # the script's run commands (read-ahead), for the progress total
        self.engine: Engine | None = None
        self.scene = Scene()
        self.summary: dict = {
            "script": str(script), "effects": [], "ranks": self.comm.Get_size(),
            "wall_seconds": 0.0, "lammps_steps": 0, "coupling_steps": 0, "iterations": 0,
            "rejections": 0, "timings": {}, "phases": [], "exit": "running",
        }
        self.coupling_log: CouplingLog | None = None
        self.thermo_every = 0   # the script's `thermo N`: the coupled run prints a line every N steps
        self.thermo_format = ThermoFormat()   # its thermo_modify line/format/colname (coupler/thermo_format.py)
        self.log_windows = log_windows   # --log-windows: LAMMPS's output of every stagger pass
        self.stagger = None
        self._fix_by_id: dict = {}
        self.force = force
        self.checkpoint_every = checkpoint_every   # --checkpoint DT: as sinter/checkpoint ... file checkpoint.restart
        self.resume = resume           # True: the run folder's checkpoint; a path: that one
        self.replay = None             # the checkpoint being resumed (coupler.restart.CheckpointState)
        self.command_index = 0         # commands dispatched so far (where a checkpoint was written)
        self.in_run = False
        self.interrupted = 0           # the signal number once SIGINT/SIGTERM arrived
        self.in_plain_run = False      # LAMMPS runs a plain `run`: a signal stops it (one rank)
        self.log_file = log_file       # LAMMPS's log now (-log, then the script's `log FILE`)
        self.screen_file = screen_file
        self.lammps_args = list(lammps_args)

    # ---- messages (rank 0 only) ---------------------------------------------------------
    def say(self, text: str) -> None:
        """A line for the terminal (rank 0, unless --quiet), also inside a coupled run.

        Parameters
        ----------
        text : str
        """
        if self.rank == 0 and not self.quiet:
            # inside a coupled run stdout is /dev/null (LAMMPS's per-window output); the stagger
            # keeps the terminal's descriptor for the coupler's own lines (skipped-solve notes)
            sys.stdout.flush()
            os.write(getattr(self.stagger, "terminal_fd", 1), (text + "\n").encode())

    def warn(self, text: str) -> None:
        """A warning on stderr (rank 0), prefixed "sinter: ".

        Parameters
        ----------
        text : str
        """
        if self.rank == 0:
            print(f"sinter: {text}", file=sys.stderr, flush=True)

    # ---- the whole run -------------------------------------------------------------------
    def execute(self) -> int:
        """Run the script; returns the exit status (0 ok, 1 numerical failure, 2 bad input,
        128 + N after signal N: SIGINT 130, SIGTERM 143).

        Returns
        -------
        int
            The exit status.
        """
        start = time.perf_counter()
        status = 0
        cwd = os.getcwd()
        watch = SignalWatch(self)
        watch.install()
        try:
            self.script = self.script.resolve()
            self.prepare_out_dir()
            self.read_ahead()
            if self.resume:
                resuming.find_checkpoint(self)
            self.start_engine()
            from coupler.terminal import Progress

            self.progress_meter = Progress(None, self.progress and self.rank == 0,
                                           interval=self.progress_interval, done=self.engine.step)
            self.execute_file(self.script)
            self.check_interrupt()   # a signal during the last command
            if self.replay is not None:
                raise ScriptError(f"the script ended before the place its checkpoint was written "
                                  f"(command {self.replay.meta['position'].get('command')}): not the run "
                                  "that wrote it")
            self.summary["exit"] = "ok"
        except ScriptError as err:
            status = 2
            self.summary["exit"] = str(err)
            if err.local:
                self.stop_every_rank(status, str(err))
            self.warn_error(str(err))
        except NumericalFailure as err:
            status = 1
            where, _, what = str(err).partition(": ")
            self.summary["exit"] = f"numerical failure: {what or where}"
            self.warn_error(f"{where}: numerical failure: {what}" if what else f"numerical failure: {err}")
        except Interrupted as err:
            status = 128 + err.signum
            self.summary["exit"] = f"interrupted ({signal.Signals(err.signum).name}){err.saved}"
            self.warn_error(f"sinter: {self.summary['exit']}")
        except Exception as err:
            # a bug, or a failure on this rank only: the others may wait for it in a collective
            self.summary["exit"] = f"internal error: {type(err).__name__}: {err}"
            if self.comm.Get_size() > 1:
                import traceback

                traceback.print_exc()
                self.stop_every_rank(1, self.summary["exit"])
            raise
        finally:
            self.progress_meter.close()
            watch.restore()
            self.summary["wall_seconds"] = time.perf_counter() - start
            self.collect_totals()
            self.write_summary(cwd)
            if self.coupling_log:
                self.coupling_log.close()
            if self.engine is not None:
                self.engine.close()
            os.chdir(cwd)
        return status

    def stop_every_rank(self, status: int, message: str) -> None:
        """An error on this rank only, under MPI: the other ranks may be waiting inside LAMMPS
        or a collective for this one. Write summary.json from here, print the message, and stop
        every rank (MPI Abort) -- never a hang.

        Parameters
        ----------
        status : int
            The exit status summary.json records.
        message : str
            The error line printed.
        """
        if self.comm.Get_size() == 1:
            return
        self.summary["wall_seconds"] = 0.0
        self.summary["failed_rank"] = self.rank
        try:
            target = self.out_dir if self.out_dir.is_absolute() else Path(self.launch_dir) / self.out_dir
            if target.is_dir():
                write_json_atomic(target / "summary.json", self.summary)
        finally:
            print(f"{message} (on MPI rank {self.rank}: every rank stops)", file=sys.stderr, flush=True)
            self.comm.Abort(status)

    def check_interrupt(self) -> None:
        """Between commands and after every accepted window (collective under MPI: every rank
        stops at the same place even if the signal reached one rank first)."""
        signum = self.interrupted
        if self.comm.Get_size() > 1:
            signum = self.comm.allreduce(signum, op=MPI.MAX)
        if not signum:
            return
        saved = ""
        if self.engine is not None and self.engine.has_box():
            if self.stagger is not None:
                name = self.stagger.checkpoint_file or "last_good.restart"
                self.stagger.write_checkpoint(name)
                saved = f": the last accepted state is saved in {name} (sinter run ... --resume)"
            else:
                self.engine.command("write_restart last_good.restart")
                saved = ": the state is saved in last_good.restart (LAMMPS restart)"
        raise Interrupted(signum, saved)

    def warn_error(self, text: str) -> None:
        """An error line on stderr (rank 0), as given.

        Parameters
        ----------
        text : str
        """
        if self.rank == 0:
            print(text, file=sys.stderr, flush=True)


    # ---- 2. run folder and LAMMPS --------------------------------------------------------
    def prepare_out_dir(self) -> None:
        """The run folder: created if missing; a finished run's folder is cleared (said on the
        terminal); a folder holding a checkpoint needs --resume (continue) or --force (start
        over); any other non-empty folder needs --force. Nothing of a previous run is mixed
        with this one's outputs."""
        self.out_dir = self.out_dir.resolve()
        verdict = None
        if self.rank == 0:
            try:
                verdict = claim_run_folder(self.out_dir, self.script, self.force, bool(self.resume))
            except ScriptError as err:
                verdict = err
        verdict = self.comm.bcast(verdict, root=0) if self.comm.Get_size() > 1 else verdict
        if isinstance(verdict, ScriptError):
            self.out_dir = None   # nothing of another run is touched, not even its summary.json
            raise verdict
        if verdict and not self.quiet:
            self.warn(verdict)
        self.summary["run_folder"] = verdict or "new"
        os.chdir(self.out_dir)

    def start_engine(self) -> None:
        args = list(self.lammps_args)
        for name_values in self.variables:
            args += ["-var"] + name_values
        if self.screen_file and not self.quiet:
            args += ["-screen", self.screen_file]
        # a resumed run continues its log (LAMMPS's -log always truncates)
        self.engine = Engine(self.comm, log=None if self.replay else self.log_file, screen=not self.quiet, args=args)
        if self.replay and self.log_file:
            self.engine.command(f"log {self.log_file} append")
        if self.scene.plugin_styles_used or self.scene.coupled:   # coupled: the global outputs (f_ID)
            self.load_plugin()
        if self.scene.coupled:
            from coupler.stagger import Stagger, coupling_columns

            columns = coupling_columns([cls for cls, _ in self.scene.declared])
            self.coupling_log = CouplingLog(Path("coupling.csv"), columns, enabled=self.rank == 0,
                                            resume_step=self.replay.meta["step"] if self.replay else None)
            self.stagger = Stagger(self)
            if self.replay:
                self.stagger.outputs.resume_at(self.replay.meta["step"])
            if self.checkpoint_every:
                self.stagger.checkpoint_every = self.checkpoint_every
                self.stagger.checkpoint_file = DEFAULT_CHECKPOINT
                self.stagger.next_checkpoint = (self.replay.meta["stagger"]["next_checkpoint"] if self.replay
                                                else self.checkpoint_every)
            self.note(f"sinter: coupled effects on: {', '.join(self.scene.effects)} (from "
                      f"{', '.join(f'{c.where}: sinter/{cls.style}' for cls, c in self.scene.declared)})")
        else:
            self.note("sinter: no sinter fix in the script: running as plain LAMMPS")

    def log_command(self) -> str:
        """The LAMMPS command that makes LAMMPS's log the script's current one again (after a
        coupled run's own log), appending.

        Returns
        -------
        str
        """
        return f"log {self.log_file} append" if self.log_file else "log none"

    def note(self, text: str) -> None:
        """A message for the terminal (unless --quiet) and, always, for log.lammps.

        Parameters
        ----------
        text : str
        """
        self.say(text)
        thermo = getattr(self.stagger, "thermo", None)
        if self.in_run and thermo is not None:   # LAMMPS's log is closed inside a coupled run
            thermo.log(text)
        else:
            self.engine.command(f'print """{text}""" screen no')

    def load_plugin(self) -> None:
        from fixes import plugin

        try:
            path = plugin.ensure_built(self.comm)
        except plugin.PluginBuildError as err:
            where = next((c.where for s, c in self.scene.pair_styles if s in plugin.PAIR_STYLES), None)
            raise ScriptError(str(err), where) from None
        self.engine.command(plugin.load_command(path))


    # ---- 4. outputs ----------------------------------------------------------------------
    def collect_totals(self) -> None:
        """The run's totals into summary.json, best effort: after some LAMMPS errors the library
        answers None to every query, and the error that stopped the run must stay the one
        reported (summary.json ``exit``), not be replaced by a failure to count steps."""
        try:
            if self.stagger is not None:
                self.stagger.report(self.summary)
            elif self.engine is not None:
                self.summary["lammps_steps"] = self.engine.step
        except (TypeError, LammpsError) as err:
            if self.summary.get("exit") in ("ok", "running"):
                raise
            self.summary["totals"] = f"incomplete: LAMMPS could not report them after the error ({err})"

    def write_summary(self, cwd: str) -> None:
        """Write summary.json atomically into the run folder (rank 0), if the folder exists.

        Parameters
        ----------
        cwd : str
            The folder a relative run folder is resolved against.
        """
        if self.rank != 0 or self.out_dir is None:
            return
        target = self.out_dir if self.out_dir.is_absolute() else Path(cwd) / self.out_dir
        if not target.exists():
            return   # failed before the run folder existed: nothing half-made is left behind
        write_json_atomic(target / "summary.json", self.summary)
