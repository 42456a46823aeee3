"""The script interpreter of ``sinter run``: the script command by command, as LAMMPS would run it.

Plain LAMMPS commands go to LAMMPS unchanged; the interpreter handles ``include`` (relative to the
including file), ``label``/``jump``/``next`` loops, ``if`` (LAMMPS evaluates the condition, the
interpreter runs the branch, so a ``run`` inside it is coupled), the ``sinter/*`` commands and
fixes, checkpoints (``write_restart``, ``sinter/checkpoint``), the dumps and ``fix print`` of
coupled scripts (written for accepted states only), and -- with sinter fixes -- ``run``, which the
stagger takes over. Variables in the commands it reads are substituted by LAMMPS itself
(``Engine.expand``). Part of :class:`coupler.runner.Runner`.
"""
from __future__ import annotations

import os
from pathlib import Path

from coupler import resume as resuming
from coupler.errors import LammpsError, NumericalFailure, ScriptError
from coupler.keywords import Keywords
from coupler.readahead import SINTER_COMMANDS, sinter_fix_style
from coupler.restart import CheckpointError
from coupler.script import Command, read_commands, resolve_input_path, split_words

#: (keyword, argument, physical dimension) of every number sinter/checkpoint reads (coupler/units.py)
CHECKPOINT_KEYWORD_UNITS = (("every", "DT", "time"),)

# LAMMPS commands whose file argument is an input, resolved against the script's folder.
INPUT_FILE_ARGUMENT = {"read_data": 1, "read_restart": 1, "read_dump": 1, "molecule": 2}


class Interpreter:
    """Runs a script's commands (part of :class:`coupler.runner.Runner`: uses its ``engine``,
    ``stagger``, ``scene``, ``summary``, ``launch_dir``, ``replay``, ``say``/``warn``)."""

    # bytes per atom of a granular run, measured order of magnitude (LAMMPS's sphere style with
    # neighbour lists, the fields, the contact graph): used only to refuse absurd requests early
    BYTES_PER_ATOM = 1000

    # ---- 3. command by command -----------------------------------------------------------
    def execute_file(self, path: Path, depth: int = 0) -> None:
        """Run the commands of one script file in order, handling ``label``, ``jump`` (within
        the file), ``next``, ``quit`` and ``if`` here so that commands they select are coupled
        and resolved like any other; the rest go to :meth:`dispatch`.

        Parameters
        ----------
        path : pathlib.Path
            The script (or included) file.
        depth : int
            Include nesting depth; deeper than 32 is a ScriptError (a recursive include).
        """
        if depth > 32:
            raise ScriptError("include nesting deeper than 32 (recursive include?)")
        commands = read_commands(path, base=Path(self.launch_dir))
        labels = {}
        for index, cmd in enumerate(commands):
            if cmd.name == "label":
                words = cmd.words
                if len(words) != 2:
                    raise ScriptError("label takes one name", cmd.where)
                labels[words[1]] = index
        pc, skip_next_jump = 0, False
        queued: list[Command] = []    # the chosen branch of an `if`, run before the next line
        while queued or pc < len(commands):
            if queued:
                cmd = queued.pop(0)
            else:
                cmd = commands[pc]
                pc += 1
            name = cmd.name
            if name == "label":
                continue
            if name == "jump":
                words = self.expand(cmd).split()
                if skip_next_jump:
                    skip_next_jump = False
                    continue
                pc = self.jump_target(words, cmd, path, labels)
                queued.clear()
                continue
            if name == "next":
                self.lammps(cmd)
                # LAMMPS deletes an exhausted index/loop variable; then the next jump is skipped
                skip_next_jump = any(self.engine.variable(v) is None for v in cmd.words[1:])
                continue
            if name == "quit":
                return
            if name == "if":
                queued = self.if_branch(cmd) + queued
                continue
            self.dispatch(cmd, depth)

    def if_branch(self, cmd: Command) -> list[Command]:
        """The commands of the branch of ``if COND then ... [elif COND ...] [else ...]`` that
        LAMMPS's own condition evaluation selects; the runner then executes them itself, so a
        ``run`` or ``include`` inside an ``if`` is coupled and resolved like any other.

        Parameters
        ----------
        cmd : Command
            The command (its text and script line).

        Returns
        -------
        list of Command
            The chosen branch's commands (at ``cmd``'s line); empty if no condition holds.
        """
        words = split_words(cmd.text, cmd.where)
        if len(words) < 4 or words[2] != "then":
            raise ScriptError("if takes: if COND then COMMAND ... [elif COND COMMAND ...] [else COMMAND ...]",
                              cmd.where)
        branches, conditions, k = [], [words[1]], 3
        current: list[str] = []
        while k < len(words):
            if words[k] == "elif" and k + 1 < len(words):
                branches.append(current)
                conditions.append(words[k + 1])
                current, k = [], k + 2
            elif words[k] == "else":
                branches.append(current)
                conditions.append(None)
                current, k = [], k + 1
            else:
                current.append(words[k])
                k += 1
        branches.append(current)
        for condition, commands in zip(conditions, branches):
            if condition is None or self.condition_true(condition, cmd):
                return [Command(text, cmd.where) for text in commands]
        return []

    def condition_true(self, condition: str, cmd: Command) -> bool:
        """Evaluate an ``if`` condition with LAMMPS's own ``if`` command.

        Parameters
        ----------
        condition : str
            The condition (e.g. ``${a} > 2``).
        cmd : Command
            The command (its text and script line).

        Returns
        -------
        bool
        """
        quoted = condition.replace('"', '\\"')
        try:
            self.engine.command(f'if "{quoted}" then "variable sinter_if string 1" '
                                f'else "variable sinter_if string 0"')
        except LammpsError as err:
            raise ScriptError(err.lammps_message, cmd.where, local=err.local) from None
        return self.engine.variable("sinter_if") == "1"

    def jump_target(self, words, cmd: Command, path: Path, labels: dict) -> int:
        """Where ``jump SELF|FILE [LABEL]`` continues; only jumps within the running file.

        Parameters
        ----------
        words : list of str
            The expanded command's words.
        cmd : Command
            The command (its text and script line).
        path : pathlib.Path
            The running file.
        labels : dict of str to int
            Label name -> its command index in the file.

        Returns
        -------
        int
            The index of the next command to run (0: the file's start).
        """
        if len(words) < 2 or len(words) > 3:
            raise ScriptError("jump takes a file (or SELF) and an optional label", cmd.where)
        target = words[1]
        if target != "SELF" and resolve_input_path(target, cmd.where.file).resolve() != Path(path).resolve():
            raise ScriptError("jump to another file is not supported by sinter run; use include", cmd.where)
        if len(words) == 2:
            return 0
        if words[2] not in labels:
            raise ScriptError(f"jump: label {words[2]} not found in {path.name}", cmd.where)
        return labels[words[2]] + 1

    def dispatch(self, cmd: Command, depth: int) -> None:
        """Execute one command: ``include``, the sinter commands and fixes, coupled ``run``,
        the accepted-state outputs, restarts and input files are handled here; everything
        else goes to LAMMPS. A resumed run skips the commands it replays.

        Parameters
        ----------
        cmd : Command
            The command (its text and script line).
        depth : int
            Include nesting depth.
        """
        name = cmd.name
        self.check_interrupt()
        if self.stagger is not None and "f_" in cmd.text:
            self.stagger.check_references(cmd.text, cmd.where)
        if name != "include":
            self.command_index += 1
            if self.replay is not None and resuming.replayed(self, cmd):
                return
        if name == "run":
            self.estimate_total_steps(cmd)
        if name == "include":
            words = self.expand(cmd).split()
            if len(words) != 2:
                raise ScriptError("include takes one file name", cmd.where)
            target = resolve_input_path(words[1], cmd.where.file)
            if not target.exists():
                raise ScriptError(f"cannot open include file {words[1]}", cmd.where)
            self.execute_file(target, depth + 1)
        elif name == "create_atoms" and self.too_many_atoms(cmd):
            pass   # (too_many_atoms raises)
        elif name.startswith("sinter/"):
            self.sinter_command(cmd)
        elif name == "fix" and sinter_fix_style(cmd.text.split()) is not None:
            self.declare_fix(cmd)
        elif name == "unfix" and cmd.text.split()[1:2] and cmd.text.split()[1] in self._fix_by_id:
            raise ScriptError("unfix of a sinter fix is not supported; use sinter/stagger or a new scene",
                              cmd.where)
        elif name == "run" and self.scene.coupled and self.stagger.fixes:   # (decision 6: plain before)
            self.coupled_run(cmd)
        elif self.scene.coupled and self.accepted_output_command(cmd):
            if not self.stagger.fixes:   # before the first sinter fix: LAMMPS's own, as in lmp
                self.lammps(cmd)
        elif name == "clear" and self.scene.coupled:
            raise ScriptError("clear is not supported in a script with sinter fixes", cmd.where)
        elif name == "write_restart" and self.scene.coupled:
            self.write_restart(cmd)
        elif name == "log":
            self.lammps(cmd)
            words = split_words(self.expand(cmd), cmd.where)
            if len(words) >= 2:   # honoured after every coupled run (which logs its windows apart)
                self.log_file = None if words[1] == "none" else words[1]
        elif name == "thermo":
            self.lammps(cmd)
            words = self.expand(cmd).split()
            self.thermo_every = int(words[1]) if len(words) == 2 and words[1].isdigit() else self.thermo_every
        elif name in ("thermo_style", "thermo_modify"):
            self.lammps(cmd)   # LAMMPS checks the command; the coupled run's lines follow it
            if name == "thermo_style":
                self.thermo_format.reset()   # a new Thermo in LAMMPS: every thermo_modify is gone
            else:
                self.thermo_format.modify(split_words(self.expand(cmd), cmd.where)[1:], cmd.where)
        elif name == "read_restart":
            text = self.with_input_path(cmd)
            restart_path = split_words(text, cmd.where)[1]
            state = resuming.read_pair(self, cmd, restart_path)
            self.lammps(cmd, text=text)
            if state is not None:
                resuming.restore_state(self, state, cmd, restart_path)
        elif name in INPUT_FILE_ARGUMENT:
            self.lammps(cmd, text=self.with_input_path(cmd))
        elif name == "run":
            if self.stagger is not None:
                self.stagger.outputs.plain_run()   # LAMMPS writes the dumps defined so far
            self.in_plain_run = True
            before = self.engine.step
            try:
                self.lammps(cmd)
            finally:
                self.in_plain_run = False
            self.progress_meter.advance(self.engine.step - before)
        else:
            self.lammps(cmd)

    def estimate_total_steps(self, cmd: Command) -> None:
        """The progress report's total when a run starts: the steps done, plus this run's and
        every later run's step count as LAMMPS evaluates them now (variables included); unknown
        (None) if the read-ahead could not list the runs or one cannot be evaluated yet.

        Parameters
        ----------
        cmd : Command
            The ``run`` about to start.
        """
        runs = self.script_runs
        later = [c for c in runs if c.where == cmd.where] if runs is not None else []
        if not later:
            self.progress_meter.total = None
            return
        index = next(k for k, c in enumerate(runs) if c.where == cmd.where)
        step, total = self.engine.step, self.progress_meter.done
        for run in runs[index:]:
            try:
                words = self.engine.expand(run.text.split('"')[0]).split()
            except LammpsError:
                self.progress_meter.total = None
                return
            if len(words) < 2 or not words[1].isdigit():
                self.progress_meter.total = None
                return
            n = int(words[1])
            n = max(n - step, 0) if "upto" in words[2:] else n
            total, step = total + n, step + n
        self.progress_meter.total = total

    def too_many_atoms(self, cmd: Command) -> bool:
        """``create_atoms ... random N``: refuse before LAMMPS allocates when N atoms cannot fit
        in this machine's memory (or in LAMMPS's 32-bit atom IDs).

        Parameters
        ----------
        cmd : Command
            The command (its text and script line).

        Returns
        -------
        bool
            False (too many atoms raises ScriptError instead).
        """
        words = split_words(self.expand(cmd), cmd.where)
        if "random" not in words or words.index("random") + 1 >= len(words):
            return False
        try:
            count = int(words[words.index("random") + 1])
        except ValueError:
            return False
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
        need = (count + self.engine.natoms) * self.BYTES_PER_ATOM
        if count + self.engine.natoms > 2**31 - 1:
            raise ScriptError(f"create_atoms random {count}: more atoms than LAMMPS's atom IDs allow (2^31 - 1)",
                              cmd.where)
        if need > memory:
            raise ScriptError(f"create_atoms random {count}: about {need / 2**30:.0f} GiB for the atoms "
                              f"(~{self.BYTES_PER_ATOM} bytes each), this machine has {memory / 2**30:.0f} GiB: "
                              "refused before LAMMPS allocates", cmd.where)
        return False

    def accepted_output_command(self, cmd: Command) -> bool:
        """Keep dumps and fix print of a coupled script for accepted states (see
        coupler.output.AcceptedStateOutput); True if the command was one of them.

        Parameters
        ----------
        cmd : Command
            The command (its text and script line).

        Returns
        -------
        bool
            Whether the command was a dump, dump_modify, undump, fix print or its unfix.
        """
        raw = split_words(cmd.text, cmd.where)
        # (LAMMPS evaluates these later, in the coupler's own print and write_dump commands: an
        # f_ID of a sinter fix among them keeps its values published, coupler/lammps_view.py)
        self.engine.note_references(cmd.text)
        if len(raw) >= 6 and raw[0] == "fix" and raw[3] == "print":
            # the printed text is substituted when each line is written, not now
            words = [w if k == 5 else self.expand(Command(w, cmd.where)) for k, w in enumerate(raw)]
        else:
            words = split_words(self.expand(cmd), cmd.where)
        out = self.stagger.outputs
        try:
            if words[0] == "dump" and len(words) >= 6:
                out.dump(words)
            elif words[0] == "dump_modify" and len(words) >= 2 and words[1] in out.dumps:
                out.dump_modify(words)
            elif words[0] == "undump" and len(words) == 2 and words[1] in out.dumps:
                out.undump(words[1])
            elif words[0] == "fix" and len(words) >= 6 and words[3] == "print":
                out.fix_print(words)
            elif words[0] == "unfix" and len(words) == 2 and words[1] in out.prints:
                out.prints.pop(words[1])
            else:
                return False
        except (ValueError, IndexError):
            raise ScriptError(f"cannot read this {words[0]} command", cmd.where) from None
        return True

    def declare_fix(self, cmd: Command) -> None:
        """A sinter fix line is reached: parse it now if it had variables, then hand it to
        the stagger, which creates its per-atom fields in LAMMPS.

        Parameters
        ----------
        cmd : Command
            The command (its text and script line).
        """
        from fixes.registry import styles

        words = split_words(self.expand(cmd), cmd.where)
        fx = self._fix_by_id.get(words[1])
        units = self.lammps_units(cmd)
        if fx is not None and fx.where == cmd.where and fx.units != units:
            # read ahead in another style than LAMMPS has (a restart file's): read it again
            self.scene.fixes.remove(fx)
            del self._fix_by_id[fx.id]
            fx = None
        if fx is None or fx.where != cmd.where:
            fx = self.make_fix(styles()[sinter_fix_style(words)], words, cmd, units=units)
            fx.check(self.scene)
        if not self.engine.has_box():
            raise ScriptError(f"fix {fx.id} sinter/{fx.style} must come after the simulation box is defined",
                              cmd.where)
        if not self.engine.has_group(fx.group):
            raise ScriptError(f"fix {fx.id} sinter/{fx.style}: group {fx.group} does not exist", cmd.where)
        ntypes = self.engine.ntypes
        for name in ("capacity", "conductivity", "sigma", "initial"):
            values = getattr(fx, name, None)
            if isinstance(values, list) and len(values) > 1 and len(values) != ntypes:
                raise ScriptError(f"fix {fx.id} sinter/{fx.style}: {name.replace('initial', 'temperature')} has "
                                  f"{len(values)} values but the box "
                                  f"has {ntypes} atom type{'s' if ntypes > 1 else ''} (one value, or one per type)",
                                  cmd.where)
        try:
            if not self.stagger.fixes:
                # from here on the dumps and fix print of the script are the accepted states'
                self.stagger.outputs.adopt()
            self.stagger.declare(fx)
        except LammpsError as err:
            raise ScriptError(f"fix {fx.id} sinter/{fx.style}: {err.lammps_message}", cmd.where,
                              local=err.local) from None

    def lammps_units(self, cmd: Command) -> str:
        """LAMMPS's unit style at a sinter fix line, refused (at the ``units`` line, else at
        this one) when the sinter keywords have no meaning in it (coupler/units.py).

        Parameters
        ----------
        cmd : Command
            The sinter fix line.

        Returns
        -------
        str
            One of coupler.units.STYLES.
        """
        from coupler.units import check_style

        style = self.summary["units"] = self.engine.unit_style
        if self.scene.units == style and self.scene.units_where is not None:
            return check_style(style, self.scene.units_where)
        try:
            return check_style(style)
        except ScriptError as err:
            raise ScriptError(f"LAMMPS's unit style here is {style} (its default without a units line, or "
                              f"the restart file's): {err.message}", cmd.where) from None

    def write_restart(self, cmd: Command) -> None:
        """``write_restart FILE`` in a coupled script: the LAMMPS restart plus the coupler's
        state (the stagger's checkpoint pair).

        Parameters
        ----------
        cmd : Command
            The command (its text and script line).
        """
        words = split_words(self.expand(cmd), cmd.where)
        if len(words) != 2 or "%" in words[1] or "*" in words[1]:
            raise ScriptError("with sinter fixes, write_restart takes one file name (no %, *, or keywords)",
                              cmd.where)
        try:
            self.stagger.write_checkpoint(words[1])
        except (LammpsError, CheckpointError) as err:
            raise ScriptError(getattr(err, "lammps_message", str(err)), cmd.where) from None

    def script_position(self) -> dict:
        """Where the script is (for --resume): the index of the command being executed, and,
        inside a coupled run, the run's end time.

        Returns
        -------
        dict
            ``command`` (int), ``in_run`` (bool), and ``run_end_time`` (s) inside a run.
        """
        position = {"command": self.command_index, "in_run": self.in_run}
        if self.in_run:
            position["run_end_time"] = self.stagger.run_end_time
            position["run_span"] = list(getattr(self, "run_span", None) or [])
            position["run_every"] = bool(getattr(self, "run_chunked", False))
        return position

    def cmd_checkpoint(self, args, cmd: Command) -> None:
        """``sinter/checkpoint every DT file NAME``: a restart (LAMMPS + coupler state) every
        DT of simulated time, atomically replacing the previous one.

        Parameters
        ----------
        args : list of str
            The words after ``sinter/checkpoint``.
        cmd : Command
            The command (its text and script line).
        """
        if self.stagger is None:
            raise ScriptError("sinter/checkpoint needs a sinter fix (plain LAMMPS: use restart)", cmd.where)
        kw = Keywords(args, cmd.where, "sinter/checkpoint")
        every = name = None
        while kw.more():
            word = kw.keyword()
            if word == "every":
                every = kw.float("every", 0.0, low_open=True)
            elif word == "file":
                name = kw.next_word("file name")
            else:
                raise kw.unknown(word)
        if every is None or name is None:
            raise kw.error("needs 'every DT file NAME'")
        stagger = self.stagger
        resumed_next = getattr(stagger, "resumed_next_checkpoint", None)
        stagger.checkpoint_every, stagger.checkpoint_file = every, name
        # a resumed run keeps the straight run's schedule
        stagger.next_checkpoint = resumed_next if resumed_next is not None else self.engine.time + every
        stagger.resumed_next_checkpoint = None

    def lammps(self, cmd: Command, text: str | None = None) -> None:
        """Hand a command to LAMMPS; its error becomes a ScriptError at the command's line.

        Parameters
        ----------
        cmd : Command
            The command (its text and script line).
        text : str, optional
            The text to execute instead of ``cmd.text`` (e.g. with a resolved file path).
        """
        try:
            self.engine.command(text or cmd.text)
        except LammpsError as err:
            raise ScriptError(err.lammps_message, cmd.where, local=err.local) from None

    def expand(self, cmd: Command) -> str:
        """The command with LAMMPS variables substituted by LAMMPS itself (for the commands
        the runner reads; LAMMPS substitutes its own).

        Parameters
        ----------
        cmd : Command
            The command (its text and script line).

        Returns
        -------
        str
        """
        try:
            return self.engine.expand(cmd.text)
        except LammpsError as err:
            raise ScriptError(err.lammps_message, cmd.where, local=err.local) from None

    def with_input_path(self, cmd: Command) -> str:
        """The command with its input file (read_data, read_restart, read_dump, molecule)
        resolved: relative to the script's folder first, then to the launch folder.

        Parameters
        ----------
        cmd : Command
            The command (its text and script line).

        Returns
        -------
        str
            The expanded command text, the file made absolute when found.
        """
        text = self.expand(cmd)
        words = split_words(text, cmd.where)
        k = INPUT_FILE_ARGUMENT[cmd.name]
        if len(words) > k and not Path(words[k]).is_absolute() and "*" not in words[k]:
            # the script's folder first (like include), then where the user launched the run
            for candidate in (resolve_input_path(words[k], cmd.where.file), Path(self.launch_dir) / words[k]):
                if candidate.exists():
                    words[k] = str(candidate)
                    return " ".join(f'"{w}"' if " " in w else w for w in words)
        return text

    # ---- sinter commands -----------------------------------------------------------------
    def sinter_command(self, cmd: Command) -> None:
        """Run a ``sinter/NAME ...`` command (phase, measure, stagger, checkpoint).

        Parameters
        ----------
        cmd : Command
            The command (its text and script line).
        """
        words = split_words(self.expand(cmd), cmd.where)
        getattr(self, SINTER_COMMANDS[words[0]])(words[1:], cmd)

    def cmd_phase(self, args, cmd: Command) -> None:
        """``sinter/phase NAME``: record a named phase start (step, time in s) in summary.json.

        Parameters
        ----------
        args : list of str
            The words after ``sinter/phase``.
        cmd : Command
            The command (its text and script line).
        """
        if len(args) != 1:
            raise ScriptError("sinter/phase takes one name", cmd.where)
        self.summary["phases"].append({"name": args[0], "step": self.engine.step, "time": self.engine.time})
        self.say(f"sinter: phase {args[0]} at t = {self.engine.time:.6g} s (step {self.engine.step})")

    def cmd_measure(self, args, cmd: Command) -> None:
        """``sinter/measure ...``: what summary.json measures (coupler.measure.parse_measure).

        Parameters
        ----------
        args : list of str
            The words after ``sinter/measure``.
        cmd : Command
            The command (its text and script line).
        """
        from coupler.measure import parse_measure

        self.summary["measure"] = parse_measure(args, cmd.where, self.engine)

    def cmd_stagger(self, args, cmd: Command) -> None:
        """``sinter/stagger ...``: the coupling loop's settings from here on.

        Parameters
        ----------
        args : list of str
            The words after ``sinter/stagger``.
        cmd : Command
            The command (its text and script line).
        """
        from coupler.coupling.settings import StaggerSettings

        settings = StaggerSettings.parse(args, cmd.where)
        self.check_stagger_settings(settings, cmd)
        if self.stagger is not None:
            self.stagger.use_settings(settings)
        self.summary["stagger"] = settings.as_dict()

    def coupled_run(self, cmd: Command, t_end: float | None = None, span: list | None = None) -> None:
        """``run N [upto] [start S] [stop T] [pre yes|no] [post yes|no] [every M COMMAND ...]``
        with sinter fixes: N steps of the script's timestep advanced by the stagger (Algorithm 1).

        ``upto``: N is the last step. ``start``/``stop``: as in LAMMPS, the steps fixes that ramp a
        value over a run see (default: the run's own); every coupling window's LAMMPS run is given
        them. ``pre``/``post``: accepted; the coupler sets LAMMPS up itself whenever needed.
        ``every M``: the run in chunks of M steps, the commands (``NULL``: none) executed after each
        chunk as the script's own (their variables substituted then, as LAMMPS does).

        Parameters
        ----------
        cmd : Command
            The command (its text and script line).
        t_end : float, optional
            The run's end time (s) when resuming inside it; None: now + N dt.
        span : list of int, optional
            The run's start and stop steps when resuming inside it.
        """
        raw = split_words(cmd.text, cmd.where)
        k = next((i for i, w in enumerate(raw) if w == "every"), len(raw))
        words = [self.expand(Command(w, cmd.where)) for w in raw[:min(k + 2, len(raw))]]
        nsteps = self.run_count(words[1] if len(words) > 1 else "", cmd)
        upto, start, stop, every = False, None, None, None
        i = 2
        while i < len(words):
            word = words[i]
            if word == "upto":
                upto, i = True, i + 1
            elif word in ("start", "stop", "every") and i + 1 < len(words):
                value = self.run_count(words[i + 1], cmd, what=word)
                start, stop, every = ((value, stop, every) if word == "start" else (start, value, every)
                                      if word == "stop" else (start, stop, value))
                i += 2
            elif word in ("pre", "post") and i + 1 < len(words) and words[i + 1] in ("yes", "no"):
                i += 2   # the coupler decides LAMMPS's set-up of every window itself
            else:
                raise ScriptError(f"run: unknown or incomplete keyword '{word}' (with sinter fixes: run N "
                                  "[upto] [start S] [stop T] [pre yes|no] [post yes|no] [every M COMMAND ...])",
                                  cmd.where)
        step = self.engine.step
        if upto:
            if nsteps < step:
                raise ScriptError(f"run {nsteps} upto: the run is already at step {step}", cmd.where)
            nsteps -= step
        if span is None:
            span = [step if start is None else start, step + nsteps if stop is None else stop]
            if span[0] > step:
                raise ScriptError(f"run: start {span[0]} is after the run's first step {step}", cmd.where)
            if span[1] < step + nsteps:
                raise ScriptError(f"run: stop {span[1]} is before the run's last step {step + nsteps}", cmd.where)
        chunks = [nsteps]
        if every is not None:
            if every == 0 or nsteps % every:
                raise ScriptError(f"run {nsteps} every {every}: N must be a multiple of M (> 0)", cmd.where)
            if t_end is not None:
                raise ScriptError("--resume: the checkpoint was written inside a 'run N every M' "
                                  "(not supported: resume from a checkpoint between runs)", cmd.where)
            chunks = [every] * (nsteps // every)
        after = [text for text in raw[k + 2:] if text != "NULL"] if every is not None else []
        for chunk in chunks:
            self.advance_coupled(chunk, cmd, t_end, span, every is not None)
            for text in after:
                self.dispatch(Command(text, cmd.where), 0)

    def run_count(self, word: str, cmd: Command, what: str = "number of steps") -> int:
        """A step count of ``run`` (an integer >= 0; ScriptError otherwise).

        Parameters
        ----------
        word : str
        cmd : Command
            The ``run`` line.
        what : str
            For the error.

        Returns
        -------
        int
        """
        try:
            value = int(word)
        except ValueError:
            raise ScriptError(f"run: expected a {what}, got '{word}'", cmd.where) from None
        if value < 0:
            raise ScriptError(f"run: {what} must be >= 0", cmd.where)
        return value

    def advance_coupled(self, nsteps: int, cmd: Command, t_end, span, chunked: bool) -> None:
        """One coupled stretch of a ``run``: the stagger advances ``nsteps`` steps (errors mapped
        to the run's line).

        Parameters
        ----------
        nsteps : int
            Steps of the script's timestep.
        cmd : Command
            The ``run`` line.
        t_end : float or None
            The end time (s) when resuming inside the run.
        span : list of int
            The script's run's start and stop steps.
        chunked : bool
            Part of a ``run N every M`` (a checkpoint inside it cannot be resumed).
        """
        self.in_run, self.run_span, self.run_chunked = True, list(span), chunked
        try:
            self.stagger.advance(nsteps, cmd, t_end=t_end, span=tuple(span))
        except LammpsError as err:
            raise ScriptError(err.lammps_message, cmd.where, local=err.local) from None
        except CheckpointError as err:
            raise ScriptError(str(err), cmd.where) from None
        except NumericalFailure as err:
            raise NumericalFailure(f"{cmd.where}: {err}") from None
        finally:
            self.in_run = False
