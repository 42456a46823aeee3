"""Run-folder outputs: summary.json (atomic), coupling.csv (one row per accepted window), the
dumps and fix print of accepted states, and LAMMPS's thermo output of accepted states.

Only rank 0 writes. summary.json is written to a temporary name and renamed, so a reader
(or a run killed mid-write) never sees half a file.
"""
from __future__ import annotations

import csv
import json
import math
import os
import time
from pathlib import Path

from coupler.thermo_format import ThermoFormat


def write_json_atomic(path: Path, data: dict) -> None:
    """summary.json-style JSON written to a temporary name and renamed (NaN/inf as null).

    Parameters
    ----------
    path : Path
        The file.
    data : dict
        JSON-serialisable (numpy scalars allowed).
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(json.dumps(_finite(data), indent=2, default=_jsonable, allow_nan=False) + "\n")
    os.replace(tmp, path)


def _finite(value):
    """NaN and inf are not JSON: they become null."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _jsonable(value):
    if hasattr(value, "item"):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value)}")


class CouplingLog:
    """coupling.csv: rows flushed as they come, so a stopped run keeps every accepted window.

    Parameters
    ----------
    path : Path
        The file (replaced).
    columns : sequence of str
        The header: the coupler's columns and those the fixes declare
        (coupler.stagger.coupling_columns). A row with any other column is an error, never
        silently dropped.
    enabled : bool
        Whether this rank writes (rank 0).
    resume_step : int, optional
        A run resumed from a checkpoint at that step keeps the rows up to it (rows written
        after it, before the run stopped, are dropped) and appends.
    """

    def __init__(self, path: Path, columns, enabled: bool, resume_step: int | None = None):
        self.enabled = enabled
        self.columns = tuple(columns)
        self.rows = 0
        self._file = None
        if enabled:
            kept = []
            if resume_step is not None and Path(path).exists():
                with open(path, newline="") as old:
                    kept = [row for row in csv.DictReader(old) if row.get("step") and int(row["step"]) <= resume_step]
            self._file = open(path, "w", newline="")
            self._writer = csv.DictWriter(self._file, fieldnames=self.columns, extrasaction="raise")
            self._writer.writeheader()
            self._writer.writerows(kept)
            self._file.flush()

    def write(self, row: dict) -> None:
        """Append one row (missing columns are empty).

        Parameters
        ----------
        row : dict
            Column name -> value; None and NaN are written as empty cells.

        Raises
        ------
        KeyError
            A column no fix declared: a fix's ``values`` and ``columns`` disagree.
        """
        unknown = [name for name in row if name not in self.columns]
        if unknown:
            raise KeyError(f"coupling.csv: column(s) {', '.join(unknown)} not declared by any fix "
                           "(add them to the fix's `columns`)")
        if not self.enabled:
            return
        clean = {k: ("" if v is None or (isinstance(v, float) and math.isnan(v)) else v) for k, v in row.items()}
        self._writer.writerow(clean)
        self._file.flush()
        self.rows += 1

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


class AcceptedStateOutput:
    """Dumps and ``fix print`` of a coupled script, written for accepted states only.

    Inside a coupled run LAMMPS re-runs a window's steps for every stagger iteration and for
    every rejected attempt, so its own periodic output would hold frames of states that were
    thrown away (and ``reset_timestep`` refuses to run with a single-file dump open). The
    runner therefore keeps these commands (``dump``, ``dump_modify``, ``undump``, ``fix ...
    print``) for itself and, after every accepted window whose step crosses a multiple of the
    output interval, writes the snapshot with ``write_dump`` (appending) and the line with
    ``print ... append``. Files and formats are as LAMMPS would write them.

    Parameters
    ----------
    engine : coupler.engine.Engine
        The gate to LAMMPS through which the snapshots and lines are written.
    """

    def __init__(self, engine):
        self.engine = engine
        self.dumps: dict = {}    # ID -> {"group", "style", "every", "file", "args", "modify", "written"}
        self.prints: dict = {}   # ID -> {"every", "text", "file", "title", "screen", "written"}
        self.last_step: int | None = None
        self.resumed = False   # --resume: files of the run continue (append), no first frame again

    def plain_run(self) -> None:
        """A plain LAMMPS run (before the first sinter fix) writes the dumps defined so far."""
        for spec in self.dumps.values():
            spec["written"] = True

    def adopt(self) -> None:
        """The first sinter fix is declared: the dumps and fix print LAMMPS ran until now (the
        commands were recorded here too) leave LAMMPS and continue as accepted-state outputs,
        appending to their files."""
        for dump_id in self.dumps:
            self.engine.command(f"undump {dump_id}")
        for fix_id, spec in self.prints.items():
            self.engine.command(f"unfix {fix_id}")
            spec["written"] = True   # LAMMPS's fix print opened its file (and wrote the title)

    def resume_at(self, step: int) -> None:
        """A resumed run: the files continue (append) from ``step``.

        Parameters
        ----------
        step : int
            The checkpoint's step.
        """
        self.resumed, self.last_step = True, step

    # ---- the script's commands ---------------------------------------------------------
    def dump(self, words) -> None:
        """A ``dump ID group style N file args`` of the script (words resolved).

        Parameters
        ----------
        words : list of str
            The command's words.
        """
        dump_id, group, style, every, filename = words[1], words[2], words[3], int(words[4]), words[5]
        self.dumps[dump_id] = {"group": group, "style": style, "every": every, "file": filename,
                               "args": words[6:], "modify": [], "written": self.resumed}

    def dump_modify(self, words) -> None:
        """A ``dump_modify ID ...`` of one of the script's dumps.

        Parameters
        ----------
        words : list of str
            The command's words.
        """
        spec = self.dumps[words[1]]
        args = list(words[2:])
        if "every" in args:   # the interval is the runner's, not a write_dump keyword
            k = args.index("every")
            spec["every"] = int(args[k + 1])
            del args[k:k + 2]
        spec["modify"] += args

    def undump(self, dump_id) -> None:
        """``undump ID``.

        Parameters
        ----------
        dump_id : str
            The dump.
        """
        self.dumps.pop(dump_id)

    def fix_print(self, words) -> None:
        """A ``fix ID group print N text ...`` of the script.

        Parameters
        ----------
        words : list of str
            The command's words (the text not yet substituted).
        """
        fix_id, every, text = words[1], int(words[4]), words[5]
        spec = {"every": every, "text": text, "file": None, "title": None, "screen": True,
                "written": self.resumed, "append": False}
        k = 6
        while k < len(words):
            key = words[k]
            if key in ("file", "append"):
                spec["file"], spec["append"] = words[k + 1], key == "append"
            elif key == "screen":
                spec["screen"] = words[k + 1] == "yes"
            elif key == "title":
                spec["title"] = words[k + 1]
            k += 2
        self.prints[fix_id] = spec

    # ---- writing -----------------------------------------------------------------------
    def due(self, every: int, step: int) -> bool:
        """Whether output every ``every`` steps is due at ``step`` (a multiple was crossed since the last accepted state).

        Parameters
        ----------
        every : int
            The interval (steps).
        step : int
            The accepted state's step.

        Returns
        -------
        bool
        """
        if every <= 0:
            return False
        if self.last_step is None:
            return step % every == 0
        return step // every > self.last_step // every

    def write(self, first: bool = False, setup: bool = True) -> None:
        """After an accepted window (or, ``first``, at the set-up of a coupled run).

        Parameters
        ----------
        first : bool
            A coupled run's set-up: write what was never written (and fix print's set-up line).
        setup : bool
            Whether this is a run's own set-up (False: a run resumed from a checkpoint inside it,
            whose set-up the straight run never did).
        """
        step = self.engine.step
        for spec in self.dumps.values():
            if (first and not spec["written"]) or self.due(spec["every"], step):
                self._write_dump(spec)
        for spec in self.prints.values():
            # LAMMPS's fix print also prints at the set-up of every run whose first step is a
            # multiple of N (FixPrint::setup): a run's first line repeats the last run's last
            at_setup = first and (not spec["written"] or (setup and spec["every"] > 0 and step % spec["every"] == 0))
            if at_setup or self.due(spec["every"], step):
                self._write_print(spec)
        self.last_step = step

    def _write_dump(self, spec) -> None:
        modify = list(spec["modify"])
        if spec["written"]:
            # LAMMPS writes ITEM: UNITS once, in a dump's first frame (every write_dump is a new
            # dump to it, so the keyword is dropped after that frame)
            modify = _without_keyword(modify, "units")
        if spec["written"] and "*" not in spec["file"]:
            modify += ["append", "yes"]
        args = " ".join(_quote(a) for a in spec["args"])
        tail = (" modify " + " ".join(_quote(m) for m in modify)) if modify else ""
        self.engine.command(f"write_dump {spec['group']} {spec['style']} {spec['file']} {args}{tail}")
        spec["written"] = True

    def _write_print(self, spec) -> None:
        target = ""
        if spec["file"]:
            if not spec["written"] and not spec["append"]:
                title = spec["title"] if spec["title"] is not None else "# Fix print output"
                self.engine.command(f'print """{title}""" file {spec["file"]} screen no')
            target = f" append {spec['file']}"
        screen = "yes" if spec["screen"] else "no"
        self.engine.command(f'print """{spec["text"]}"""{target} screen {screen}')
        spec["written"] = True


def _without_keyword(words: list[str], keyword: str) -> list[str]:
    """dump_modify words without ``keyword VALUE`` (each occurrence)."""
    out, k = [], 0
    while k < len(words):
        if words[k] == keyword and k + 1 < len(words):
            k += 2
            continue
        out.append(words[k])
        k += 1
    return out


def _quote(word: str) -> str:
    return f'"{word}"' if (" " in word or not word) else word


class ThermoOutput:
    """LAMMPS's thermo output of a coupled run, for accepted states only (docs/lammps_users.md).

    LAMMPS computes the script's ``thermo_style`` itself (``Engine.thermo_now``); this class
    prints it as LAMMPS does: a header and the first line when a run starts, a line whenever an
    accepted state crosses a multiple of ``thermo N`` (every state with N = 1), the run's last
    state, and LAMMPS's "Loop time" line, in the script's thermo_modify line, format and colname
    (coupler/thermo_format.py; by default LAMMPS's one-line format, integers ``%10d``, floats
    ``% -14.8g``, header cells centred in 11 and 14 characters). Rank 0 writes them to the
    terminal and appends them to the script's log file, which LAMMPS has closed meanwhile (its
    output of the stagger's passes goes to ``log.windows.lammps`` only with ``--log-windows``).

    Parameters
    ----------
    every : int
        The script's ``thermo N`` (0: first and last lines only).
    log_path : str or None
        The log file the lines are appended to (None: none).
    show : bool
        Whether this rank prints to the terminal (rank 0, not --quiet).
    writes : bool
        Whether this rank writes the log (rank 0).
    style : coupler.thermo_format.ThermoFormat, optional
        The script's thermo_modify settings (None: LAMMPS's defaults).
    """

    def __init__(self, every: int, log_path, show: bool, writes: bool, style: ThermoFormat | None = None):
        self.every = int(every)
        self.log_path = log_path
        self.show = show
        self.writes = writes
        self.style = style if style is not None else ThermoFormat()
        self.fd = 1
        self.last_step: int | None = None
        self._started = time.perf_counter()

    def header_text(self, values: dict) -> str | None:
        """The header of ``values`` (keyword -> value) as LAMMPS prints it (None: none, style
        multi).

        Parameters
        ----------
        values : dict
            From ``Engine.thermo_now``.

        Returns
        -------
        str or None
        """
        return self.style.header(values)

    def line_text(self, values: dict, step: int = 0, cpu: float = 0.0) -> str:
        """One thermo line of ``values`` as LAMMPS prints it.

        Parameters
        ----------
        values : dict
            From ``Engine.thermo_now``.
        step : int
            The state's step (style multi's banner).
        cpu : float
            Seconds since the run began (style multi's banner).

        Returns
        -------
        str
        """
        return self.style.line(values, step, cpu)

    def start(self, step: int, values: dict) -> None:
        """A run starts: the header and the line of the current state.

        Parameters
        ----------
        step : int
        values : dict
        """
        self._started = time.perf_counter()
        header = self.header_text(values)
        if header is not None:
            self.emit(header)
        self.emit(self.line_text(values, step, 0.0))
        self.last_step = step

    def due(self, step: int) -> bool:
        """Whether the accepted state at ``step`` gets a line (it crossed a multiple of N).

        Parameters
        ----------
        step : int

        Returns
        -------
        bool
        """
        if self.every <= 0 or self.last_step is None or step == self.last_step:
            return False
        return step // self.every > self.last_step // self.every

    def line(self, step: int, values: dict) -> None:
        """The line of the accepted state at ``step``.

        Parameters
        ----------
        step : int
        values : dict
        """
        self.emit(self.line_text(values, step, time.perf_counter() - self._started))
        self.last_step = step

    def finish(self, seconds: float, procs: int, steps: int, atoms: int) -> None:
        """LAMMPS's closing line of a run and the blank line after it.

        Parameters
        ----------
        seconds : float
            Wall time of the run.
        procs : int
        steps : int
            LAMMPS steps of the run (the accepted trajectory's).
        atoms : int
        """
        footer = self.style.footer()
        if footer is not None:
            self.emit(footer)
        self.emit(f"Loop time of {seconds:g} on {procs} procs for {steps} steps with {atoms} atoms\n")

    def setup_text(self, path) -> None:
        """What LAMMPS printed for the run's set-up (``path``: a log it wrote it to), as lmp shows
        it before a run's first thermo line -- pair-coefficient mixing, neighbour lists, "Setting
        up Verlet run", memory -- without the set-up's own thermo block and the coupler's
        commands; the file is removed (rank 0).

        Parameters
        ----------
        path : str
        """
        if not self.writes:
            return
        try:
            lines = open(path).read().splitlines()
            os.unlink(path)
        except OSError:
            return
        kept, in_thermo = [], False
        for line in lines:
            words = line.split()
            # the set-up's thermo block follows the memory line, in any thermo_modify line style
            # (one: a header, whatever its colnames; yaml: "---"; multi: a "---- Step" banner)
            memory = line.startswith("Per MPI rank memory allocation")
            if memory or words[:1] == ["Step"] or line == "---" or line.startswith("------------ Step"):
                if memory:
                    kept.append(line)
                in_thermo = True
                continue
            if line.startswith("Loop time of"):
                in_thermo = False
                continue
            if in_thermo or words[:1] in (["run"], ["log"]) or not line.strip():
                continue
            kept.append(line)
        for line in kept:
            self.emit(line)

    def log(self, text: str) -> None:
        """A line for the log only (the coupler's notes inside a coupled run, while LAMMPS's
        log is closed).

        Parameters
        ----------
        text : str
        """
        if self.writes and self.log_path:
            with open(self.log_path, "a") as log:
                log.write(text + "\n")

    def emit(self, text: str) -> None:
        """One line to the terminal and the log (rank 0).

        Parameters
        ----------
        text : str
        """
        if self.show:
            os.write(self.fd, (text + "\n").encode())
        if self.writes and self.log_path:
            with open(self.log_path, "a") as log:
                log.write(text + "\n")
