"""coupling.csv: one row per accepted coupling window, each column's unit in its header
(``time [s]``, in the script's unit style), and its readers (docs/coupling_csv.md).

Only rank 0 writes. Readers take the bare column names (``time``); files written before the
header carried units read the same.
"""
from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import numpy as np

#: how a header cell carries its unit, as the post CSVs write it: "time [us]"
_UNIT_IN_HEADER = re.compile(r"^(?P<name>.*?) \[(?P<unit>[^\]]*)\]$")


def coupling_units(fixes, style: str | None) -> dict[str, str]:
    """The unit of every coupling.csv column that has one, in the run's unit style (the
    coupler's time and dt; the fixes' declared ``Column.unit``). Steps, counts, fractions and the
    relative errors err_* have none.

    Parameters
    ----------
    fixes : sequence of SinterFix classes or instances
        Instances where known (a class gives its declared units; an instance can refine them).
    style : str or None
        The script's ``units`` style (None or an unknown one: si).

    Returns
    -------
    dict of str to str
        Column -> unit text (e.g. ``"us"``, ``"nA/um^2"``).
    """
    from coupler.units import STYLES, label, relabel

    style = style if style in STYLES else "si"
    units = {"time": label("time", style), "dt": label("time", style)}
    for fx in fixes:   # an instance knows its parameters (fixes/base.py column_units), a class not
        declared = {c.name: c.unit for c in fx.columns} if isinstance(fx, type) else fx.column_units()
        units.update({name: relabel(unit, style) for name, unit in declared.items() if unit and unit != "-"})
    return units


def coupling_header(columns, units: dict) -> list[str]:
    """coupling.csv's header row: ``NAME [UNIT]``, or ``NAME`` for a column without a unit.

    Parameters
    ----------
    columns : sequence of str
    units : dict of str to str

    Returns
    -------
    list of str
    """
    return [f"{name} [{units[name]}]" if units.get(name) else name for name in columns]


def split_header(cell: str) -> tuple[str, str]:
    """(name, unit) of a coupling.csv header cell ("" when it has none).

    Parameters
    ----------
    cell : str

    Returns
    -------
    tuple of str
    """
    match = _UNIT_IN_HEADER.match(cell)
    return (match.group("name"), match.group("unit")) if match else (cell, "")


def read_coupling_rows(path) -> list[dict[str, str]]:
    """coupling.csv's rows, keyed by the bare column names (``time``, not ``time [s]``).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    list of dict
        Column -> the cell's text ("" for an empty cell); [] for a file without rows.
    """
    with open(path, newline="") as handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if header is None:
            return []
        names = [split_header(cell)[0] for cell in header]
        return [dict(zip(names, row)) for row in reader if row]


def read_coupling_table(path) -> dict[str, np.ndarray]:
    """coupling.csv as column (bare name) -> float array, empty cells NaN.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict of str to ndarray

    Raises
    ------
    ValueError
        A cell that is not a number, or no header row.
    """
    with open(path, newline="") as handle:
        header = next(csv.reader(handle), None)
    if not header:
        raise ValueError("no header row")
    names = [split_header(cell)[0] for cell in header or []]
    rows = read_coupling_rows(path)
    return {name: np.array([float(row[name]) if row.get(name, "") != "" else np.nan for row in rows])
            for name in names}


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
    units : dict of str to str, optional
        Column -> unit (``coupling_units``): the header reads ``time [s]`` (docs/coupling_csv.md).
    """

    def __init__(self, path: Path, columns, enabled: bool, resume_step: int | None = None, units=None):
        self.enabled = enabled
        self.columns = tuple(columns)
        self.rows = 0
        self._file = None
        if enabled:
            kept = []
            if resume_step is not None and Path(path).exists():
                kept = [row for row in read_coupling_rows(path) if row.get("step") and int(row["step"]) <= resume_step]
            self._file = open(path, "w", newline="")
            csv.writer(self._file).writerow(coupling_header(self.columns, units or {}))
            self._writer = csv.DictWriter(self._file, fieldnames=self.columns, extrasaction="raise")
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
