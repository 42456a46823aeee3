"""Dump I/O and run-folder files for ``sinter post``: LAMMPS ``dump custom`` text files opened as
one MDAnalysis Universe (public API: ``format="LAMMPSDUMP"``, ``additional_columns``), a frame scan
that checks them first, the step -> time map, and summary.json, coupling.csv and platen.dat.
Units as in the run (its unit style; SI in the paper's scene).
"""
from __future__ import annotations

import json
import mmap
import pathlib
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import MDAnalysis as mda

from coupler.coupling_csv import read_coupling_table

AXES = "xyz"
REQUIRED_COLUMNS = ("id", "radius")
#: the positions a dump may carry, in the order they are preferred: wrapped, then unwrapped
POSITION_COLUMNS = (("x", "y", "z"), ("xu", "yu", "zu"))
#: MDAnalysis's coordinate convention of each
_CONVENTION = {("x", "y", "z"): "unscaled", ("xu", "yu", "zu"): "unwrapped"}
# Per-atom fields of coupled runs are dump columns d_NAME (docs/design.md decision 3): every one the
# dumps share is read; which fields a run has, its fixes declare (summary.json "post_fields").
FIELD_PREFIX = "d_"
TEMPERATURE_COLUMN = "d_temperature"
CURRENT_COLUMN = "d_current"
POST_FOLDER = "post"
DUMP_PATTERN = "dump*.lammpstrj"
SNAPSHOTS_WITHOUT_PHASES = 4

# One regex pass over the mmapped dump (C speed) finds every frame's step and atom count; MDAnalysis's
# reader assumes n_atoms + 9 lines per frame and would misparse a dump whose count changes.
_FRAME_HEAD = re.compile(rb"ITEM: TIMESTEP[ \t]*\r?\n\s*(-?\d+)\s*\r?\n"
                         rb"ITEM: NUMBER OF ATOMS[ \t]*\r?\n\s*(\d+)")
_ATOMS_HEAD = re.compile(rb"ITEM: ATOMS[ \t]+([^\r\n]*)")
_BOX_HEAD = re.compile(rb"ITEM: BOX BOUNDS[ \t]*([^\r\n]*)")
# `dump_modify time yes` / `units yes` add header items MDAnalysis's reader does not know: they are
# read here (time per frame, the unit style) and left out of the copy MDAnalysis reads.
_EXTRA_HEADER_ITEM = re.compile(rb"ITEM: (TIME|UNITS|ELAPSED)[ \t]*\r?\n[^\r\n]*\r?\n")
_TIME_ITEM = re.compile(rb"ITEM: TIME[ \t]*\r?\n\s*(\S+)")
_UNITS_ITEM = re.compile(rb"ITEM: UNITS[ \t]*\r?\n\s*(\S+)")
_BOX_LOWS = re.compile(rb"ITEM: BOX BOUNDS[^\r\n]*\r?\n\s*(\S+)[^\r\n]*\r?\n\s*(\S+)[^\r\n]*\r?\n\s*(\S+)")


class PostError(ValueError):
    """A run folder or dump cannot be post-processed; ``str(err)`` is a one-line reason."""


class RunFolderError(PostError):
    """The run folder is missing, has no dumps, or a metadata file is unreadable."""


class DumpError(PostError):
    """A dump file cannot be read as a LAMMPS ``dump custom`` text file with the needed columns."""


class AtomCountChangedError(DumpError):
    """The number of atoms changes between frames (MDAnalysis needs a constant count)."""


# ----------------------------------------------------------------------------------------------
# Dumps
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DumpHeader:
    """What one scan of a dump file found: frame steps, atom count, columns, periodic flags.

    Parameters
    ----------
    path : pathlib.Path
        The dump file.
    steps : ndarray of int
        The LAMMPS timestep of each frame.
    n_atoms : int
        Atoms per frame (the same in every frame).
    columns : tuple of str
        The per-atom columns.
    periodic : tuple of bool
        Periodic flags of x, y, z (BOX BOUNDS).
    positions : tuple of str
        The position columns (x y z, or xu yu zu).
    times : ndarray or None
        Each frame's simulated time (``dump_modify time yes``), in the run's time unit.
    unit_style : str or None
        The LAMMPS unit style (``dump_modify units yes``).
    extra_items : bool
        Whether the header has items MDAnalysis cannot read (TIME, UNITS, ELAPSED).
    """

    path: pathlib.Path
    steps: np.ndarray
    n_atoms: int
    columns: tuple[str, ...]
    periodic: tuple[bool, bool, bool]
    positions: tuple[str, ...] = ("x", "y", "z")
    times: np.ndarray | None = None
    unit_style: str | None = None
    extra_items: bool = False


def scan_dump(path: str | pathlib.Path) -> DumpHeader:
    """Check a dump file frame by frame without parsing the atoms.

    Raises :class:`AtomCountChangedError` naming the file and the first frame (0-based, and its
    timestep) whose atom count differs from frame 0, and :class:`DumpError` for an empty file, a file
    that is not a text dump, header items MDAnalysis cannot read, or missing required columns.

    Parameters
    ----------
    path : str or pathlib.Path
        A LAMMPS text dump.

    Returns
    -------
    DumpHeader
    """
    path = pathlib.Path(path)
    if path.stat().st_size == 0:
        raise DumpError(f"{path}: empty dump file")
    with open(path, "rb") as handle, mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ) as data:
        heads = _FRAME_HEAD.findall(data)
        if not heads:
            raise DumpError(f"{path}: not a LAMMPS text dump (no 'ITEM: TIMESTEP' / "
                            "'ITEM: NUMBER OF ATOMS' header)")
        extra = _EXTRA_HEADER_ITEM.search(data) is not None
        times = [float(t) for t in _TIME_ITEM.findall(data)]
        style = _UNITS_ITEM.search(data)
        style = style.group(1).decode() if style else None
        atoms = _ATOMS_HEAD.search(data)
        box = _BOX_HEAD.search(data)
        # Match groups view the mmap: copy them out before it closes.
        atoms_line = atoms.group(1).decode() if atoms else ""
        box_line = box.group(1).decode() if box else ""
    steps = np.array([int(step) for step, _ in heads], dtype=np.int64)
    counts = np.array([int(count) for _, count in heads], dtype=np.int64)
    changed = np.flatnonzero(counts != counts[0])
    if changed.size:
        frame = int(changed[0])
        raise AtomCountChangedError(
            f"{path}: atom count changes from {counts[0]} to {counts[frame]} at frame {frame} "
            f"(timestep {steps[frame]}); post-processing needs a constant number of atoms")
    columns = tuple(atoms_line.split())
    positions = next((names for names in POSITION_COLUMNS if all(n in columns for n in names)), None)
    missing = [name for name in REQUIRED_COLUMNS if name not in columns]
    if missing or positions is None:
        lacking = " ".join(missing + ([] if positions else ["x y z (or xu yu zu)"]))
        raise DumpError(f"{path}: dump lacks column(s) {lacking} "
                        f"(use dump custom with {' '.join(REQUIRED_COLUMNS)} x y z)")
    flags = box_line.split()[-3:]
    periodic = tuple(flag.startswith("p") for flag in flags) if len(flags) == 3 else (False,) * 3
    return DumpHeader(path, steps, int(counts[0]), columns, periodic, positions,
                      np.array(times) if len(times) == len(steps) else None, style, extra)


def box_lows(paths: Sequence[str | pathlib.Path]) -> np.ndarray:
    """The lower box bounds of every frame of these dumps, in order (n_frames, 3).

    Parameters
    ----------
    paths : sequence of str or pathlib.Path
        The dump files, in the order their frames are read.

    Returns
    -------
    ndarray
        xlo, ylo, zlo per frame.
    """
    lows = []
    for path in paths:
        with open(path, "rb") as handle, mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ) as data:
            lows += [[float(v) for v in match] for match in _BOX_LOWS.findall(data)]
    return np.array(lows, dtype=float).reshape(-1, 3)


def _readable_copy(path: pathlib.Path) -> pathlib.Path:
    """A copy of a dump without the header items MDAnalysis cannot read (TIME, UNITS, ELAPSED:
    their values are in its DumpHeader), in a temporary folder removed when the process ends."""
    import atexit, shutil, tempfile  # noqa: E401
    global _COPIES
    if _COPIES is None:
        _COPIES = pathlib.Path(tempfile.mkdtemp(prefix="sinter-post-"))
        atexit.register(shutil.rmtree, _COPIES, True)
    target = _COPIES / f"{len(list(_COPIES.iterdir()))}-{path.name}"
    with open(path, "rb") as handle, mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ) as data:
        target.write_bytes(_EXTRA_HEADER_ITEM.sub(b"", data))
    return target


_COPIES: pathlib.Path | None = None


@dataclass(frozen=True)
class DumpSet:
    """Dump files of one run, in time order, with the columns all of them share.

    Parameters
    ----------
    files : tuple of pathlib.Path
        In order of their first timestep.
    n_atoms : int
        Atoms per frame.
    columns : tuple of str
        The columns every file has.
    periodic : tuple of bool
        Periodic flags of x, y, z.
    steps : ndarray of int
        The timesteps of all frames.
    times : ndarray or None
        The simulated time of every frame when every file carries it (``dump_modify time yes``).
    unit_style : str or None
        The LAMMPS unit style a file names (``dump_modify units yes``).
    positions : tuple of str
        The position columns read (x y z, or xu yu zu).
    """

    files: tuple[pathlib.Path, ...]
    n_atoms: int
    columns: tuple[str, ...]
    periodic: tuple[bool, bool, bool]
    steps: np.ndarray
    times: np.ndarray | None = None
    unit_style: str | None = None
    positions: tuple[str, ...] = ("x", "y", "z")

    def has(self, column: str) -> bool:
        """Whether every dump file has ``column``.

        Parameters
        ----------
        column : str

        Returns
        -------
        bool
        """
        return column in self.columns


def find_dumps(run_dir: str | pathlib.Path) -> list[pathlib.Path]:
    """The run folder's ``dump*.lammpstrj`` files (sorted by name; :func:`open_dumps` orders
    them by time).

    Parameters
    ----------
    run_dir : str or pathlib.Path

    Returns
    -------
    list of pathlib.Path
    """
    return sorted(pathlib.Path(run_dir).glob(DUMP_PATTERN))


def dump_series(paths: Sequence[pathlib.Path]) -> dict[str, list[pathlib.Path]]:
    """Dump files grouped by dump: names equal but for their digits are one dump written one
    file per frame (LAMMPS's ``dump.*.lammpstrj``).

    Parameters
    ----------
    paths : sequence of pathlib.Path

    Returns
    -------
    dict of str to list of pathlib.Path
        Name pattern (digits as ``*``) -> its files, sorted by name.
    """
    groups: dict[str, list[pathlib.Path]] = {}
    for path in sorted(paths):
        groups.setdefault(re.sub(r"\d+", "*", path.name), []).append(path)
    return groups


def open_dumps(paths: Sequence[str | pathlib.Path], extra_columns: Sequence[str] = ()):
    """Open one or several dump files as one MDAnalysis Universe. Returns ``(universe, DumpSet)``.

    Files are ordered by their first timestep (LAMMPS's ``dump.*.lammpstrj`` names do not sort
    numerically as strings). ``radius``, ``x``, ``y``, ``z``, the known field columns and
    `extra_columns` are requested as MDAnalysis ``additional_columns``: they arrive in
    ``ts.data[name]`` as float64 sorted by atom id, in the LAMMPS frame. (MDAnalysis's own
    ``ts.positions`` are float32 and shifted so the box starts at 0: not usable against the
    ``measure`` slab or for contact tests at round-off.) The Universe is built with ``dt=1`` so that
    ``ts.time`` is the LAMMPS step; real time comes from a :class:`StepClock`.

    Parameters
    ----------
    paths : sequence of str or pathlib.Path
        The dump files (at least one, the same atom count).
    extra_columns : sequence of str
        More per-atom columns to read.

    Returns
    -------
    universe : MDAnalysis.Universe
    dumps : DumpSet
    """
    if not paths:
        raise DumpError("no dump files given")
    headers = sorted((scan_dump(path) for path in paths), key=lambda header: int(header.steps[0]))
    first = headers[0]
    for header in headers[1:]:
        if header.n_atoms != first.n_atoms:
            raise AtomCountChangedError(
                f"{header.path}: atom count changes from {first.n_atoms} (in {first.path.name}) to "
                f"{header.n_atoms} at frame 0 (timestep {header.steps[0]}); post-processing needs a "
                "constant number of atoms")
    positions = first.positions
    if any(header.positions != positions for header in headers[1:]):
        raise DumpError(f"{headers[1].path}: its positions are {' '.join(headers[1].positions)}, those of "
                        f"{first.path.name} {' '.join(positions)}: one kind of positions for all dumps")
    shared = [name for name in first.columns if all(name in h.columns for h in headers[1:])]
    wanted = ["radius", *positions, *(name for name in shared if name.startswith(FIELD_PREFIX)), *extra_columns]
    wanted += [name for name in shared if "bond" in name.lower()]
    additional = list(dict.fromkeys(name for name in wanted if name in shared))
    # the documented MDAnalysis way; a header item it cannot read (time, units) is left out of
    # the copy it reads
    files = [str(_readable_copy(h.path) if h.extra_items else h.path) for h in headers]
    with warnings.catch_warnings():
        # Granular dumps have no mass column and need none here; the mass guess is irrelevant.
        warnings.filterwarnings("ignore", message="Guessed all Masses")
        universe = mda.Universe(files[0], files if len(files) > 1 else files[0],
                                topology_format="LAMMPSDUMP", format="LAMMPSDUMP",
                                additional_columns=additional, dt=1.0,
                                lammps_coordinate_convention=_CONVENTION[positions])
    times = (np.concatenate([h.times for h in headers]) if all(h.times is not None for h in headers)
             else None)
    style = next((h.unit_style for h in headers if h.unit_style), None)
    dump_set = DumpSet(tuple(header.path for header in headers), first.n_atoms, tuple(shared),
                       first.periodic, np.concatenate([header.steps for header in headers]), times, style,
                       positions)
    return universe, dump_set


# ----------------------------------------------------------------------------------------------
# Time
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StepClock:
    """Maps LAMMPS timesteps to simulated time (s).

    Dumps carry only the step. With an adaptive stagger dt varies, so time is interpolated linearly
    between known (step, time) pairs (coupling.csv rows, summary.json phases); within one coupling
    window the mechanics step is constant, so the interpolation is exact there. Beyond the known
    range the end segments' slopes extrapolate.

    Parameters
    ----------
    steps : ndarray of float
        Known timesteps, increasing, distinct.
    times : ndarray of float
        Their simulated times (s).
    """

    steps: np.ndarray
    times: np.ndarray

    @classmethod
    def from_pairs(cls, steps, times) -> "StepClock | None":
        """Clock through the given pairs, or None when fewer than two distinct steps are known.

        Parameters
        ----------
        steps : array_like of float
            Timesteps (non-finite pairs are dropped; the first time of a repeated step is kept).
        times : array_like of float
            Their times (s).

        Returns
        -------
        StepClock or None
        """
        steps = np.asarray(steps, dtype=float)
        times = np.asarray(times, dtype=float)
        keep = np.isfinite(steps) & np.isfinite(times)
        unique_steps, first = np.unique(steps[keep], return_index=True)
        if unique_steps.size < 2:
            return None
        return cls(unique_steps, times[keep][first])

    @classmethod
    def uniform(cls, timestep: float, step0: float = 0.0, time0: float = 0.0) -> "StepClock":
        """Constant timestep (s) through (step0, time0).

        Parameters
        ----------
        timestep : float
            Seconds per step.
        step0 : float
            A known step.
        time0 : float
            Its time (s).

        Returns
        -------
        StepClock
        """
        return cls(np.array([step0, step0 + 1.0]), np.array([time0, time0 + timestep]))

    def __call__(self, steps) -> np.ndarray:
        steps = np.asarray(steps, dtype=float)
        slope_lo = (self.times[1] - self.times[0]) / (self.steps[1] - self.steps[0])
        slope_hi = (self.times[-1] - self.times[-2]) / (self.steps[-1] - self.steps[-2])
        inside = np.interp(steps, self.steps, self.times)
        below = self.times[0] + slope_lo * (steps - self.steps[0])
        above = self.times[-1] + slope_hi * (steps - self.steps[-1])
        return np.where(steps < self.steps[0], below, np.where(steps > self.steps[-1], above, inside))


# ----------------------------------------------------------------------------------------------
# Run folder
# ----------------------------------------------------------------------------------------------
def read_summary(run_dir: pathlib.Path) -> dict:
    """summary.json as a dict ({} when absent).

    Parameters
    ----------
    run_dir : pathlib.Path

    Returns
    -------
    dict
    """
    path = run_dir / "summary.json"
    if not path.exists():
        return {}
    try:
        summary = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise RunFolderError(f"{path}: not valid JSON ({err})") from None
    if not isinstance(summary, dict):
        raise RunFolderError(f"{path}: expected a JSON object")
    return summary


def read_coupling(run_dir: pathlib.Path) -> dict[str, np.ndarray] | None:
    """coupling.csv as column name -> float array (empty cells, i.e. absent effects, are NaN).

    Parameters
    ----------
    run_dir : pathlib.Path

    Returns
    -------
    dict of str to ndarray, or None
        None when the folder has no coupling.csv.
    """
    path = run_dir / "coupling.csv"
    if not path.exists():
        return None
    try:
        table = read_coupling_table(path)   # its header carries units: "time [s]"
    except ValueError as err:
        raise RunFolderError(f"{path}: unreadable CSV ({err})") from None
    return table


def read_platen(run_dir: pathlib.Path) -> tuple[np.ndarray, np.ndarray] | None:
    """platen.dat (lines 'time platen_x platen_force', '#' header) as (time s, position m).

    Parameters
    ----------
    run_dir : pathlib.Path

    Returns
    -------
    (ndarray, ndarray) or None
        Times (s) and platen positions (m); None when absent or empty.
    """
    path = run_dir / "platen.dat"
    if not path.exists():
        return None
    try:
        table = np.loadtxt(path, comments="#", ndmin=2)
    except ValueError as err:
        raise RunFolderError(f"{path}: unreadable ({err})") from None
    if table.shape[0] == 0 or table.shape[1] < 2:
        return None
    return table[:, 0], table[:, 1]


def run_clock(summary: dict, coupling: dict | None, timestep: float | None) -> StepClock | None:
    """The best step -> time map: coupling.csv and phase (step, time) pairs, else a constant
    `timestep` (CLI) or summary.json's ``timestep``, anchored at a known pair if any; else None.

    Parameters
    ----------
    summary : dict
        summary.json (its ``phases`` and ``timestep``).
    coupling : dict or None
        coupling.csv columns (its ``step`` and ``time``).
    timestep : float or None
        ``--timestep`` (s).

    Returns
    -------
    StepClock or None
    """
    steps, times = [], []
    if coupling is not None and "step" in coupling and "time" in coupling:
        steps.append(coupling["step"])
        times.append(coupling["time"])
    for phase in summary.get("phases") or []:
        if "step" in phase and "time" in phase:
            steps.append([phase["step"]])
            times.append([phase["time"]])
    if steps:
        clock = StepClock.from_pairs(np.concatenate(steps), np.concatenate(times))
        if clock is not None:
            return clock
    timestep = timestep if timestep is not None else summary.get("timestep")
    if timestep is None:
        return None
    anchor_step = float(np.concatenate(steps)[0]) if steps else 0.0
    anchor_time = float(np.concatenate(times)[0]) if steps else 0.0
    return StepClock.uniform(float(timestep), anchor_step, anchor_time)
