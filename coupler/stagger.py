"""A coupled run: the sinter fixes, coupled time and what happens to an accepted window.

``Stagger.advance(nsteps)`` replaces LAMMPS's ``run nsteps`` when sinter fixes are present: it
sets LAMMPS up, calls the fixes' ``setup``/``begin_run`` hooks, and advances window by window
through the coupling loop (coupler/coupling/loop.py, the paper's Algorithm 1). An accepted window
goes to coupling.csv (the coupler's columns and those the fixes declare), to the accepted-state
output (dumps, fix print), to the terminal (coupler/terminal.py) and, when due, to a checkpoint.

The fixes' hooks are called in the stage order (fixes.registry.stage_order: a fix after those it
needs or uses) and only for the fixes whose stage mask declares them (coupler/api.py). Solver
settings (``sinter/stagger``, coupler/coupling/settings.py) are kept apart from the physics.
"""
from __future__ import annotations

import math
import time

import numpy as np

from coupler import api
from coupler.coupling.acceleration import make_acceleration
from coupler.coupling.controller import WindowController
from coupler.coupling.loop import WindowLoop
from coupler.coupling.predictor import Predictor
from coupler.coupling.settings import StaggerSettings
from coupler.errors import NumericalFailure
from coupler.graph import build_graph
from coupler.lammps_view import SETUP_LOG, STAGGER_GLOBALS, STAGGER_ID, LammpsView
from coupler.measure import volume_fraction
from coupler.coupling_csv import coupling_units
from coupler.output import AcceptedStateOutput, ThermoOutput
from coupler.terminal import silenced_stdout
from fixes.registry import stage_order

EXTERNAL_FIX = "sinter_forces"
#: coupling.csv columns of the coupler itself; the error columns and the fixes' follow
CORE_COLUMNS = ("step", "time", "dt", "iterations", "passes", "inferred", "rejected", "err_r")


def coupling_columns(classes) -> list[str]:
    """coupling.csv's header for fixes of these classes (or instances), in the stage order.

    Parameters
    ----------
    classes : sequence of SinterFix classes or instances, in script order

    Returns
    -------
    list of str
        step, time, dt, iterations, passes (LAMMPS passes run), inferred (iterations inferred,
        ``exact_repeat``), rejected, err_r, err_NAME of every converged field, contacts,
        volume_fraction, solid_fraction, then every fix's declared columns.
    """
    ordered = [classes[k] for k in stage_order(classes)]
    errors = list(dict.fromkeys(c.column for cls in ordered for c in cls.converge))
    columns = list(CORE_COLUMNS) + errors + ["contacts", "volume_fraction", "solid_fraction"]
    for cls in ordered:
        columns += [c.name for c in cls.columns if c.name not in columns]
    return columns


class Stagger(LammpsView):
    """Owns coupled time: ``advance(nsteps)`` replaces LAMMPS's ``run nsteps``.

    Parameters
    ----------
    runner : Runner
        The run it belongs to: engine, summary, coupling log, terminal settings.
    """

    def __init__(self, runner):
        self.runner = runner
        self.engine = runner.engine
        self.comm = runner.engine.comm
        self.settings = StaggerSettings()
        self.acceleration = make_acceleration(self.settings)
        self.predictor = Predictor(self.settings.predictor)
        self.pending_predictor = None   # a checkpoint's predictor history, taken at the next run
        self.fixes: list = []
        self.wall_ids: list[str] = []
        self.timings: dict[str, float] = {}
        self.coupling_steps = self.iterations = self.rejections = 0
        # LAMMPS steps and passes in windows, iterations inferred (exact_repeat; 2-cycle tails), accepted steps
        self.lammps_steps = self.lammps_passes = self.inferred_iterations = self.coupled_steps_accepted = 0
        self.cycle_iterations, self.coupled_seconds = 0, 0.0
        self.dt: float | None = None
        self.current_ready = False
        self.window_start_time = 0.0
        self.started, self.need_pre = False, True
        self.last_graph = None
        self.force_fixes: list = []
        self.outputs = AcceptedStateOutput(runner.engine)
        self.loop = WindowLoop(self)
        self.thermo = None
        self.globals: dict = {}      # LAMMPS fix ID -> fixes.plugin.outputs.GlobalVector
        self.gate = None             # the output gate of the run in progress (fixes/plugin/outputs.py)
        self.known_natoms = None     # atoms the fixes know (new ones get the fields' initial values)
        self.known_max_tag = 0
        self.replay_deviation = 0.0  # largest |x_replay - x_accepted| of a replayed window (m)
        self.replays = 0
        self.last_window = (0.0, 0, {})
        self.last_row: dict = {}      # coupling.csv's last row (the stagger's global outputs read it)
        self.resumed = False
        self.checkpoint_every = None
        self.checkpoint_file = None
        self.next_checkpoint = math.inf
        self.resumed_forces = None   # saved f and torque of a checkpoint, put back at the first set-up
        self.run_end_time = None
        self.run_span = None       # (start, stop) steps of the script's run (LAMMPS's run start/stop)

    def use_settings(self, settings: StaggerSettings) -> None:
        """New ``sinter/stagger`` settings (take effect at the next window).

        Parameters
        ----------
        settings : StaggerSettings
        """
        self.settings = settings
        self.acceleration = make_acceleration(settings)
        if settings.predictor != self.predictor.name:   # the same predictor keeps its history
            self.predictor = Predictor(settings.predictor)

    # ---- declaration ---------------------------------------------------------------------
    def declare(self, fx) -> None:
        """A sinter fix line was reached: create its fields now, so later dumps can name them.

        Parameters
        ----------
        fx : SinterFix
            The fix of the line.
        """
        from fixes.plugin.outputs import GlobalVector

        self.engine.add_fields(fx.fields)
        self.engine.define_contact_computes()
        if STAGGER_ID not in self.globals:
            self.globals[STAGGER_ID] = GlobalVector(self.engine, STAGGER_ID, len(STAGGER_GLOBALS))
        if fx.global_vector:
            self.globals[fx.id] = GlobalVector(self.engine, fx.id, len(fx.global_vector))
        for wall in getattr(fx, "walls", ()):
            if wall not in self.wall_ids:
                self.wall_ids.append(wall)
        self.fixes.append(fx)
        self.fixes = [self.fixes[k] for k in stage_order(self.fixes)]
        if fx.has(api.MECHANICS_FORCE) and not self.force_fixes:
            # one fix external for all per-step Python forces (bonds); LAMMPS calls it in
            # post_force of every mechanics step
            self.engine.command(f"fix {EXTERNAL_FIX} all external pf/callback 1 1")
            self.engine.set_external_callback(EXTERNAL_FIX, self._external_force)
        if fx.has(api.MECHANICS_FORCE):
            self.force_fixes.append(fx)
        fx.attach(self.engine)
        if not self.resume_fix(fx):
            fx.declare(self.engine)

    def _external_force(self, step, nlocal, tag, x, fext) -> None:
        """fix external callback: fext is never zeroed by LAMMPS, so overwrite it every call."""
        t0 = time.perf_counter()
        fext[...] = 0.0
        for fx in self.force_fixes:
            fx.mechanics_force(self.engine, fext)
        self.add_time("forces", time.perf_counter() - t0)

    def add_time(self, stage: str, seconds: float) -> None:
        """Add seconds to a stage's timing (summary.json ``timings``).

        Parameters
        ----------
        stage : str
        seconds : float
        """
        self.timings[stage] = self.timings.get(stage, 0.0) + seconds

    @property
    def mechanics_fed(self) -> bool:
        return any(fx.feeds_mechanics for fx in self.fixes)

    # ---- what the fixes are handed -------------------------------------------------------
    def context(self, dt: float, iteration: int) -> api.Context:
        """The window context of the fixes' hooks (coupler/api.py).

        Parameters
        ----------
        dt : float
            The window (s).
        iteration : int
            K (0 outside the loop).

        Returns
        -------
        coupler.api.Context
        """
        return api.Context(self.engine, self.settings, dt, iteration,
                           graph=self.last_graph if iteration == 0 else None,
                           build_graph=self._build_graph, last_graph=self.last_graph,
                           note=self.runner.say, warn=self.runner.warn, fixes=self.fixes)

    def _build_graph(self):
        self.last_graph = None   # not held while the new one is read (a graph is ~50 B per contact)
        self.last_graph = build_graph(self.engine, self.wall_ids, self.timings)
        return self.last_graph

    def hook(self, bit: int, ctx) -> None:
        """Call one stage hook of every fix that declares it, in the stage order, timed.

        Parameters
        ----------
        bit : int
            The stage (a coupler.api mask bit).
        ctx : coupler.api.Context
        """
        name = api.HOOKS[bit]
        for fx in self.fixes:
            if fx.has(bit):
                t0 = time.perf_counter()
                getattr(fx, name)(ctx)
                dt = time.perf_counter() - t0
                fx.seconds += dt
                self.add_time(f"{fx.style}", dt)

    # ---- the coupled run -----------------------------------------------------------------
    def run_bounds(self, nsteps: int) -> tuple[int, int] | None:
        """``start``/``stop`` of a window's LAMMPS run: the script's run's, widened to hold the
        window (windows shorter than one timestep make a run take more steps than N).

        Parameters
        ----------
        nsteps : int
            The window's steps.

        Returns
        -------
        (int, int) or None
        """
        if self.run_span is None:
            return None
        step = self.engine.step
        return min(self.run_span[0], step), max(self.run_span[1], step + nsteps)

    def advance(self, nsteps: int, cmd, t_end: float | None = None,
                span: tuple[int, int] | None = None) -> None:
        """The script's ``run nsteps``: advance the simulated time by nsteps x timestep, in
        windows of whole steps of the script's timestep (coupler.coupling.controller.WindowController.steps).

        Parameters
        ----------
        nsteps : int
            Steps of the script's timestep.
        cmd : Command
            The ``run`` line.
        t_end : float, optional
            The end time (s) of a run resumed from a checkpoint written inside it.
        span : (int, int), optional
            The script's run's start and stop steps (default: now and now + nsteps).
        """
        eng = self.engine
        user_dt = eng.dt
        resumed_inside = t_end is not None   # continuing a run from a checkpoint written inside it
        s = self.settings
        s.check_names(["r"] + [m.name for m in self.loop.converged_fields()])
        dt_max = s.dt_max if s.dt_max is not None else user_dt
        dt_min = s.dt_min if s.dt_min is not None else dt_max * 1e-6
        controller = WindowController(s, dt_min, dt_max)
        if self.dt is None:
            self.dt = min(s.dt if s.dt is not None else dt_max, dt_max)
        self.dt = min(self.dt, dt_max)
        t_end = eng.time + nsteps * user_dt if t_end is None else t_end
        run_length = t_end - eng.time
        self.run_end_time = t_end
        self.run_span = span if span is not None else (eng.step, eng.step + nsteps)
        first_step = eng.step
        gate = self.output_gate(cmd)
        # LAMMPS's time-dependent fixes see the script's run from its first step to its last, as
        # under lmp (run N start/stop): the set-ups and thermo use the span too (coupler/engine.py)
        eng.run_bounds = self.run_span
        show = self.comm.Get_rank() == 0 and not self.runner.quiet
        self.thermo = ThermoOutput(self.runner.thermo_every, self.runner.log_file, show, self.comm.Get_rank() == 0,
                                   self.runner.thermo_format)
        # LAMMPS's output of the run's set-up goes to the log as lmp's does (its thermo block aside,
        # ThermoOutput.setup_text); of the passes: off the terminal, into log.windows.lammps with --log-windows
        eng.command(f"log {SETUP_LOG}")
        wall = time.perf_counter()
        try:
            with silenced_stdout(show) as terminal:
                self.thermo.fd = terminal
                self.start_run(gate, setup=resumed_inside is False)
                # round-off allowance of the end test: never more than a 1e-9 share of the run
                # itself (a dt_max far beyond the run length would otherwise end it at once)
                while t_end - eng.time > 1e-9 * max(min(dt_max, run_length), abs(t_end)):
                    window = min(self.dt, t_end - eng.time)
                    before = eng.step
                    self.loop.window(window, user_dt, controller)
                    self.runner.progress_meter.advance(eng.step - before)
                    self.runner.check_interrupt()
                self.finish_publishing()
                if self.thermo.last_step != eng.step:
                    self.thermo.line(eng.step, self.thermo_values())
                self.thermo.finish(time.perf_counter() - wall, self.comm.Get_size(), eng.step - first_step,
                                   eng.natoms)
        finally:
            self.coupled_seconds += time.perf_counter() - wall
            self.thermo.fd = 1   # the saved descriptor is closed now
            eng.gate(None)
            if gate:
                gate.release()
            self.gate = None
            eng.run_bounds = None
            eng.command(self.runner.log_command())   # the script's log (lmp -log, `log FILE`)
            if eng.dt != user_dt:   # (fix pour refuses any timestep command)
                eng.command(f"timestep {user_dt!r}")
        self.runner.say(
            f"sinter: coupled run to t = {eng.time:.6g} s: {self.coupling_steps} windows, "
            f"{self.iterations} iterations, {self.rejections} rejections, dt = {self.dt:.3g} s")

    @property
    def terminal_fd(self) -> int:
        """Where the coupler's own lines go while LAMMPS's output is silenced."""
        return self.thermo.fd if self.thermo is not None else 1

    # ---- an accepted window --------------------------------------------------------------
    def accept_window(self, window, nsub, k, errors, passes: int | None = None, inferred: int = 0) -> None:
        """The fixes commit (``accept``), then coupling.csv, outputs, terminal, checkpoint.

        Parameters
        ----------
        window : float
            Its length (s).
        nsub : int
            Mechanics steps.
        k : int
            Iterations.
        errors : dict
            w by measure name.
        passes, inferred : int
            LAMMPS passes of the accepted attempt; its iterations inferred (``exact_repeat``).
        """
        ctx = self.context(window, k)
        ctx.graph = self.last_graph
        self.hook(api.ACCEPT, ctx)
        t0 = time.perf_counter()
        self.loop.record_accepted()   # the predictor's history, before a checkpoint saves it
        self.current_ready = True
        self.coupling_steps += 1
        self.coupled_steps_accepted += nsub
        self.last_window = (window, k, errors)
        row = self.last_row = {**self.row(window, k, errors), "passes": passes, "inferred": inferred}
        self.publish(ctx)
        self.runner.coupling_log.write(row)
        self.outputs.write()
        if self.thermo.due(self.engine.step):
            self.thermo.line(self.engine.step, self.thermo_values())
        self.maybe_checkpoint()
        self.add_time("accepted_output", time.perf_counter() - t0)   # coupling.csv, outputs, thermo, checkpoints

    def row(self, window, k, errors) -> dict:
        """coupling.csv's row of the accepted window just finished.

        Parameters
        ----------
        window : float
            (s)
        k : int
            Iterations.
        errors : dict
            w by measure name.

        Returns
        -------
        dict
        """
        eng = self.engine
        row = {"step": eng.step, "time": eng.time, "dt": window, "iterations": k,
               "rejected": self.rejections,
               "contacts": self.last_graph.ncontacts if self.last_graph is not None else None}
        row.update({f"err_{name}": value for name, value in errors.items()})
        ctx = self.context(window, k)
        for fx in self.fixes:
            if fx.columns:
                row.update(fx.values(ctx))
        measure = self.runner.summary.get("measure")
        if measure:
            row["volume_fraction"], row["solid_fraction"] = volume_fraction(eng, measure, self.last_graph)
            self.last_fractions = (row["volume_fraction"], row["solid_fraction"])
        return row

    def dump_checkpoint(self, cp, path: str) -> None:
        """A checkpoint as a LAMMPS text dump (id, x, v, omega, fields), from the saved arrays:
        written when LAMMPS itself cannot be restored any more. Collective; rank 0 writes.

        Parameters
        ----------
        cp : Checkpoint
        path : str
            The dump file.
        """
        names = ["x", "v", "omega"] + [n for n in cp.arrays if n.startswith("d_")]
        parts = self.comm.gather((cp.tags, {n: cp.arrays[n] for n in names}), root=0)
        if self.comm.Get_rank() != 0:
            return
        tags = np.concatenate([t for t, _ in parts])
        order = np.argsort(tags)
        columns = [tags[order][:, None].astype(float)]
        header = ["id"]
        for name in names:
            values = np.concatenate([a[name] for _, a in parts])[order]
            columns.append(values.reshape(len(tags), -1))
            header += ([f"{name}{c}" for c in ("x", "y", "z")] if name in ("v", "omega") else
                       ["x", "y", "z"] if name == "x" else [name])
        boxlo, boxhi = self.engine.box()[:2]
        with open(path, "w") as out:
            out.write(f"ITEM: TIMESTEP\n{cp.step}\nITEM: NUMBER OF ATOMS\n{len(tags)}\n"
                      "ITEM: BOX BOUNDS ff ff ff\n")
            for lo, hi in zip(boxlo, boxhi):
                out.write(f"{lo!r} {hi!r}\n")
            out.write("ITEM: ATOMS " + " ".join(header) + "\n")
            np.savetxt(out, np.hstack(columns), fmt="%.17g")

    def fail(self, outcome, errors, window, cp) -> None:
        """No convergence (or a NaN) at dt_min: restore the last accepted state, save it, stop.

        Parameters
        ----------
        outcome : str
            reject | nan.
        errors : dict
            w by measure name.
        window : float
            (s)
        cp : Checkpoint
            The last accepted state.
        """
        eng = self.engine
        eng.restore(cp)
        self.write_checkpoint("last_good.restart")
        measured = ", ".join(f"w_{name} = {value:.3g}" for name, value in errors.items())
        # (the paper's fields keep their names: w_r, w_theta)
        tols = "/".join(f"{self.settings.tolerance(name):g}" for name in errors)
        what = ("a NaN or inf appeared in positions or converged fields" if outcome == "nan" else
                f"no convergence in {self.settings.iterations} iterations ({measured}, TOL = {tols})")
        raise NumericalFailure(
            f"at t = {eng.time:.6g} s the window is already at dt_min = {window:.3g} s and {what}; "
            f"the last accepted state is saved in last_good.restart")

    # ---- checkpoint and restart (the format: coupler/restart.py) -----------------------------
    def resume_fix(self, fx) -> bool:
        """Give a fix declared after ``read_restart`` its saved state; True if it had one.

        Parameters
        ----------
        fx : SinterFix

        Returns
        -------
        bool
        """
        saved = getattr(self, "pending_fix_states", {}).pop(fx.id, None)
        if saved is None:
            return False
        fx.load_state(saved)
        return True

    def rebuild_graph(self) -> None:
        """The contact graph of the current state (after a checkpoint's LAMMPS set-up)."""
        self._build_graph()

    def write_checkpoint(self, path: str) -> None:
        """LAMMPS restart + coupler state (coupler/restart.py), atomically, one generation.

        Parameters
        ----------
        path : str
            The LAMMPS restart file (the coupler's state beside it).
        """
        from coupler.restart import write_checkpoint

        with self.rollback_allowed():   # (the checkpoint anchors LAMMPS's time: reset_timestep)
            write_checkpoint(self, path, self.runner.script_position())

    def maybe_checkpoint(self) -> None:
        every = self.checkpoint_every
        if every and self.engine.time >= self.next_checkpoint - 1e-12 * every:
            # the schedule first: the checkpoint carries the next due time
            while self.next_checkpoint <= self.engine.time + 1e-12 * every:
                self.next_checkpoint += every
            self.write_checkpoint(self.checkpoint_file)

    # ---- summary ---------------------------------------------------------------------------
    def report(self, summary: dict) -> None:
        """The run's totals into summary.json (collective: timings of every rank).

        Parameters
        ----------
        summary : dict
            Filled in place.
        """
        summary["coupling_steps"] = self.coupling_steps
        summary["iterations"] = self.iterations
        summary["rejections"] = self.rejections
        summary["lammps_steps"] = self.engine.step
        summary.update(lammps_steps_run=self.lammps_steps, lammps_passes=self.lammps_passes,
                       inferred_iterations=self.inferred_iterations, cycle_inferred_iterations=self.cycle_iterations,
                       coupled_steps_accepted=self.coupled_steps_accepted, coupled_run_seconds=round(self.coupled_seconds, 6),
                       setups_for_thermo=self.engine.setups_for_tallies)   # docs/lammps_users.md sec. 1
        if self.replays:
            summary["replayed_windows"] = self.replays
            summary["replay_max_deviation"] = self.replay_deviation
        summary["timings"] = {k: round(v, 6) for k, v in self.timings.items()}
        per_rank = self.comm.gather(summary["timings"], root=0) if self.comm.Get_size() > 1 else [summary["timings"]]
        summary["timings_per_rank"] = per_rank
        for fx in self.fixes:
            summary.update(fx.summary())
        # what `sinter post` analyses: the fixes' declared post-processing fields that exist
        if getattr(self, "last_fractions", None) is not None:
            summary["volume_fraction_end"], summary["solid_fraction_end"] = self.last_fractions
        from coupler.units import STYLES, relabel

        style = summary.get("units") if summary.get("units") in STYLES else "si"
        summary["coupling_units"] = coupling_units(self.fixes, style)   # as coupling.csv's header writes them
        summary["post_fields"] = {pf.field: {"unit": relabel(pf.unit, style), "description": pf.description}
                                  for fx in self.fixes for pf in fx.post_fields if pf.field in self.engine.fields}
