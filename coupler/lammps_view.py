"""What LAMMPS's own outputs see of a coupled run (docs/lammps_users.md): part of
:class:`coupler.stagger.Stagger`.

- the global outputs of the sinter fixes and of the stagger as LAMMPS fixes (f_ID, f_ID[n]:
  fixes/plugin/fix_sinter_globals.cpp), written at every accepted state;
- the output gate: the time-dependent LAMMPS fixes that observe (fix ave/*, vector, ...) or insert
  atoms (fix pour, deposit) stay out of the stagger's passes and see the replay of each accepted
  window only, with the fields frozen at their accepted values;
- atoms that appear (create_atoms between runs, fix pour, fix deposit) get the fields' initial
  values from the fixes (``SinterFix.new_atoms``).
"""
from __future__ import annotations

import re
from contextlib import contextmanager

import numpy as np
from mpi4py import MPI

from coupler import api
from coupler.errors import ScriptError

SETUP_LOG = ".sinter_setup.log"   # LAMMPS's output of a coupled run's set-up, passed on (run folder)
#: the LAMMPS fix ID of the stagger's own global outputs (f_stagger[n])
STAGGER_ID = "stagger"
STAGGER_GLOBALS = (
    api.Global("iterations", "", "iterations K of the last accepted window"),
    api.Global("window", "s", "length of the last accepted window"),
    api.Global("windows", "", "accepted windows since the start"),
    api.Global("rejections", "", "rejected windows since the start"),
    api.Global("err_r", "", "position error w_r of the last accepted window (eq 47)"),
    api.Global("contacts", "", "touching pairs of the accepted state"),
    api.Global("volume_fraction", "", "volume fraction of sinter/measure (0 without it)"),
    api.Global("solid_fraction", "", "solid fraction of sinter/measure, lens overlaps removed (0 without it)"),
)


_FIX_REFERENCE = re.compile(r"\bf_([A-Za-z0-9_]+)\[(\d+)\]")


class LammpsView:
    """The LAMMPS side of a coupled run (a part of Stagger: uses its ``engine``, ``comm``,
    ``fixes``, ``loop``, ``globals``, ``outputs``, ``thermo``, ``runner``, ``settings``,
    ``last_graph``, ``last_window``, ``last_row``, ``context()`` and ``hook()``): a run's start as
    LAMMPS's outputs see it, the output gate and replay, new atoms, the global outputs."""

    globals_pending = False   # the global outputs' publication deferred (publish)

    def start_run(self, gate, setup: bool = True) -> None:
        """LAMMPS's set-up (as lmp's `run`), the fixes' setup/begin_run hooks, the global
        outputs, the first thermo line; then the gated fixes are kept out of the passes.

        Parameters
        ----------
        gate : fixes.plugin.outputs.OutputGate
            The run's time-dependent LAMMPS fixes.
        setup : bool
            Whether this is the run's own start (False: resumed inside it; see AcceptedStateOutput.write).
        """
        eng = self.engine
        eng.setup()   # (also initialises the contact computes)
        eng.command("log log.windows.lammps append" if self.runner.log_windows else "log none")
        eng.pass_statistics = self.runner.log_windows
        self.thermo.setup_text(SETUP_LOG)
        self.need_pre = False
        if not self.started and self.resumed_forces is not None:
            # the forces of velocity Verlet's last half step, as the checkpointed run kept them
            eng.set_by_tag(self.resumed_forces["atoms.tag"], {"f": self.resumed_forces["atoms.f"],
                                                              "torque": self.resumed_forces["atoms.torque"]})
            eng.restore_contact_state()   # the restart file's contact history, as written
            self.resumed_forces = None
        ctx = self.context(self.dt, 0)
        ctx.build_graph()
        if not self.started:
            if not self.resumed:   # a restarted run continues from the saved fix states
                self.hook(api.SETUP, ctx)
            self.started = True
            self.known_natoms, self.known_max_tag = eng.natoms, self._max_tag()
        else:
            self.absorb_new_atoms(ctx)
        self.hook(api.BEGIN_RUN, ctx)
        self.loop.begin_run()   # the predictor continues from (or starts at) this state
        self.publish(ctx)
        self.outputs.write(first=True, setup=setup)
        self.gate = gate
        if gate and self.mechanics_fed and self.settings.implicit:
            eng.gate(gate)   # passes may be repeated: the gated fixes see the replays only
        elif gate:
            gate.pass_through()   # every window's first pass is its accepted one
        self.thermo.start(eng.step, self.thermo_values())

    def thermo_values(self) -> dict:
        """The script's thermo_style at the current state (coupler/engine.py thermo_now).

        Returns
        -------
        dict
            Header -> value.
        """
        return self.engine.thermo_now()

    def steps_to_output(self) -> int | None:
        """Steps from now to the next step a dump, fix print or thermo line is due at (None:
        none is): a window ends there at the latest, so output lands on multiples of N as in lmp.

        Returns
        -------
        int or None
        """
        step = self.engine.step
        every = [spec["every"] for spec in self.outputs.dumps.values()]
        every += [spec["every"] for spec in self.outputs.prints.values()] + [self.runner.thermo_every]
        gaps = [n - step % n for n in every if n and n > 0]
        return min(gaps) if gaps else None

    def output_gate(self, cmd):
        """The run's time-dependent LAMMPS fixes: those that observe (fix ave/*, vector, ...) or
        insert (fix pour, deposit) are gated (see :meth:`replay_window`); any other one would
        refuse the stagger's rollback (LAMMPS's reset_timestep) and changes the mechanics, so the
        run is refused at its line.

        Parameters
        ----------
        cmd : Command
            The run line.

        Returns
        -------
        fixes.plugin.outputs.OutputGate
            Empty (false) when there is nothing to gate.
        """
        from fixes.plugin.outputs import INSERTING_STYLES, OBSERVING_STYLES, OutputGate, time_dependent_fixes

        found = time_dependent_fixes(self.engine)
        for fid, style, _, _ in found:
            if style not in OBSERVING_STYLES + INSERTING_STYLES:
                raise ScriptError(f"fix {fid} {style} is time-dependent and acts on the mechanics: a coupled "
                                  "window cannot be rolled back with it (LAMMPS's reset_timestep refuses it); "
                                  f"unfix it before this run (supported: fix {', '.join(OBSERVING_STYLES)}, "
                                  f"{', '.join(INSERTING_STYLES)})", cmd.where)
        return OutputGate(self.engine, found)

    @contextmanager
    def rollback_allowed(self):
        """Between runs (a checkpoint, write_restart): LAMMPS's time-dependent fixes (fix pour,
        ave/time, ...) allow reset_timestep at the current step while inside (inside a run the
        gate has already made them allow it).

        Yields
        ------
        None
        """
        from fixes.plugin.outputs import OutputGate, time_dependent_fixes

        gate = None if self.gate is not None else OutputGate(self.engine, time_dependent_fixes(self.engine))
        if gate:
            gate.pass_through()
        try:
            yield
        finally:
            if gate:
                gate.release()

    def replay_window(self, cp, window: float, nsub: int, h: float) -> None:
        """The accepted window once more from its checkpoint, with the gated fixes in and the
        fields frozen at their accepted values: LAMMPS's time-dependent fixes (fix ave/*, vector,
        pour, deposit, ...) see the accepted trajectory only, in order, once each. The mechanics
        is deterministic, so the replay ends where the accepted pass ended (the largest difference
        is kept in summary.json ``replay_max_deviation``); atoms inserted by the replay get the
        fields' initial values. Only when such fixes exist (one extra pass per window).

        Parameters
        ----------
        cp : Checkpoint
            The window's start.
        window : float
            Its length (s).
        nsub : int
            Its mechanics steps.
        h : float
            The mechanics step (s).
        """
        gate, eng = self.gate, self.engine
        if not gate or not gate.closed:
            return
        ctx = self.context(window, self.last_window[1])
        ctx.graph = self.last_graph
        self.publish(ctx)   # during the window f_ID holds the window's values
        tags, x = eng.tags().copy(), eng.atoms("x").copy()
        eng.restore(cp, fields=False)
        gate.open(cp.step, cp.step + nsub)
        eng.gate(None)
        try:
            self.loop._mechanics(cp, window, nsub, h)
        finally:
            eng.gate(gate)
        self.replays += 1
        now = eng.tags()
        common, mine, theirs = np.intersect1d(now, tags, return_indices=True)
        local = float(np.max(np.abs(eng.atoms("x")[mine] - x[theirs]))) if len(common) else 0.0
        deviation = self.comm.allreduce(local, op=MPI.MAX) if self.comm.Get_size() > 1 else local
        if deviation > self.replay_deviation:
            self.replay_deviation = deviation
        if eng.natoms != self.known_natoms:
            ctx = self.context(window, 0)
            ctx.build_graph()
            self.absorb_new_atoms(ctx)

    def _max_tag(self) -> int:
        tags = self.engine.tags()
        local = int(tags.max()) if len(tags) else 0
        return int(self.comm.allreduce(local, op=MPI.MAX)) if self.comm.Get_size() > 1 else local

    def absorb_new_atoms(self, ctx) -> None:
        """Atoms created since the fixes last looked (create_atoms between runs, fix pour, fix
        deposit) get the fields' initial values (``SinterFix.new_atoms``). Collective.

        Parameters
        ----------
        ctx : coupler.api.Context
            Its graph includes the new atoms.
        """
        eng = self.engine
        if eng.natoms == self.known_natoms:
            return
        tags = eng.tags()
        fresh = np.sort(tags[tags > self.known_max_tag]).astype(np.int64)
        if self.comm.Get_size() > 1:
            fresh = np.sort(np.concatenate(self.comm.allgather(fresh)))
        self.known_natoms, self.known_max_tag = eng.natoms, self._max_tag()
        if not len(fresh):
            return
        for fx in self.fixes:
            fx.new_atoms(ctx, fresh)

    def publish(self, ctx, force: bool = False) -> None:
        """The fixes' global outputs (and the stagger's) into their LAMMPS fixes: f_ID[n].
        Collective. Deferred while no LAMMPS command given so far can read them
        (Engine.fix_reference_possible): :meth:`finish_publishing` writes them at the run's end.

        Parameters
        ----------
        ctx : coupler.api.Context
            The accepted state's context.
        force : bool
            Write them now in any case.
        """
        if not force and not self.engine.fix_reference_possible(self.globals):
            # no command so far can read them: LAMMPS never evaluates f_ID during this run, so
            # they are published once, at its end (finish_publishing), from the same state
            self.globals_pending = True
            return
        self.globals_pending = False
        nan = float("nan")
        for fx in self.fixes:
            if not fx.global_vector:
                continue
            values = fx.global_values(ctx)
            names = [g.name for g in fx.global_vector]
            unknown = [k for k in values if k not in names]
            if unknown:
                raise KeyError(f"fix {fx.id} sinter/{fx.style}: global value(s) {', '.join(unknown)} not declared "
                               "in its global_vector")
            self.globals[fx.id].set([_defined(values.get(name, nan)) for name in names])
        window, k, errors = self.last_window
        row = self.last_row
        if STAGGER_ID in self.globals:
            self.globals[STAGGER_ID].set([_defined(v if v is not None else nan) for v in (
                k, window, self.coupling_steps, self.rejections, errors.get("r", nan), row.get("contacts"),
                row.get("volume_fraction"), row.get("solid_fraction"))])

    def finish_publishing(self) -> None:
        """The global outputs of the last accepted state, if their publication was deferred
        (:meth:`publish`): at a coupled run's end, so that any later command reads them.
        Collective."""
        if not self.globals_pending:
            return
        window, k, _ = self.last_window
        ctx = self.context(window, k)
        ctx.graph = self.last_graph
        self.publish(ctx, force=True)

    def global_names(self, fix_id: str):
        """The declared global outputs of a LAMMPS fix ID the coupler created (None: not one).

        Parameters
        ----------
        fix_id : str

        Returns
        -------
        tuple of coupler.api.Global or None
        """
        if fix_id == STAGGER_ID and STAGGER_ID in self.globals:
            return STAGGER_GLOBALS
        fx = next((f for f in self.fixes if f.id == fix_id), None)
        return fx.global_vector if fx is not None and fx.global_vector else None

    def check_references(self, text: str, where) -> None:
        """A command naming f_ID[n] of a sinter fix (or of the stagger) beyond its global vector is
        refused at its own line, with the names of the vector's entries.

        Parameters
        ----------
        text : str
            The command.
        where : Where
            Its line.
        """
        for match in _FIX_REFERENCE.finditer(text):
            names = self.global_names(match.group(1))
            n = int(match.group(2))
            if names is not None and not 1 <= n <= len(names):
                listed = ", ".join(f"[{k}] {g.name}" + (f" ({g.unit})" if g.unit else "")
                                   for k, g in enumerate(names, start=1))
                raise ScriptError(f"f_{match.group(1)}[{n}]: fix {match.group(1)} has {len(names)} global "
                                  f"values: {listed}", where)


def _defined(value) -> float:
    """A global output as LAMMPS reports an undefined one (an open circuit's resistance, model
    zohdi's voltage, an empty box's temperature): 0, a number LAMMPS's variables can take."""
    value = float(value)
    return value if np.isfinite(value) else 0.0
