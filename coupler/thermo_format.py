"""LAMMPS's thermo line, as ``thermo_modify format|colname|line`` shape it, for the thermo output
of a coupled run (coupler/output.py ThermoOutput; docs/lammps_users.md sec. 1).

LAMMPS computes the values (coupler/engine.py ``thermo_now``); this module writes them as LAMMPS's
``Thermo`` class does (src/thermo.cpp, 22 Jul 2025): each column's C format is, first, the one
``format N|keyword`` gave it, then ``format int|float``, then the column's word of ``format
line``, then the style's default (one: ``% -14.8g`` and ``%10d ``; multi: ``%14.4f`` and
``%14d``; yaml: ``%.15g`` and ``%d``), followed by a blank (one), ``, `` (yaml) or preceded by
``NAME     = `` (multi, three columns a line). ``colname`` renames a column in the header.
``thermo_style`` starts afresh (LAMMPS makes a new Thermo, every thermo_modify setting is lost).
The other thermo_modify keywords (temp, press, norm, lost, warn, flush) act on the values or on
LAMMPS itself: LAMMPS applies them. The tests are tests/test_thermo_format.py (against LAMMPS's
own printed lines) and tests/test_lammps_habits.py (a coupled run against ``lmp``).
"""
from __future__ import annotations

import re

from coupler.errors import ScriptError

# LAMMPS's thermo header names whose keyword is not the name in lower case (src/thermo.cpp)
_THERMO_HEADERS = {"PotEng": "pe", "KinEng": "ke", "TotEng": "etotal", "Volume": "vol", "T/CPU": "tpcpu",
                   "S/CPU": "spcpu", "CPULeft": "cpuremain", "TimeoutLeft": "timeremain", "E_impro": "eimp",
                   "Diheds": "dihedrals", "Impros": "impropers"}

# the styles' default C formats (float, int), src/thermo.cpp FORMAT_*_DEFAULT
_DEFAULTS = {"one": ("% -14.8g", "%10d "), "multi": ("%14.4f", "%14d"), "yaml": ("%.15g", "%d")}
_MULTI_HEADER = "------------ Step {:14} ----- CPU = {:12.7g} (sec) -------------"

# one C conversion: flags, width, precision, length modifier (ignored: Python's ints and floats
# need none), conversion character
_CONVERSION = re.compile(r"%(?P<spec>[-+ #0]*(?:\d+)?(?:\.\d*)?)(?:hh|h|ll|l|L|q|j|z|t)?(?P<conv>[diouxXeEfFgG%])"
                         r"|%(?P<bad>.?)")
# thermo_modify keywords and how many words each takes after itself (colname and format: 1 or 2)
_OTHER_KEYWORDS = {"temp": 1, "press": 1, "lost": 1, "lost/bond": 1, "warn": 1, "norm": 1, "flush": 1}


def thermo_keyword(header: str) -> str:
    """The thermo keyword of a LAMMPS thermo header (PotEng -> pe, E_pair -> epair, Temp -> temp).

    Parameters
    ----------
    header : str

    Returns
    -------
    str
    """
    if header in _THERMO_HEADERS:
        return _THERMO_HEADERS[header]
    if header.startswith("E_"):
        return "e" + header[2:].lower()
    return header.lower()


def c_format(fmt: str, value) -> str:
    """``snprintf(buf, fmt, value)`` for a C format with one conversion (``%12.6g``, ``%8ld``,
    ``T=%g``, ``%%``; length modifiers are ignored).

    Parameters
    ----------
    fmt : str
        Checked by ``check_c_format``.
    value : int or float

    Returns
    -------
    str
    """
    def convert(match):
        if match.group("conv") == "%":
            return "%"
        return ("%" + match.group("spec") + match.group("conv")) % value
    return _CONVERSION.sub(convert, fmt)


def check_c_format(fmt: str) -> str | None:
    """Why ``fmt`` cannot format one thermo value (None: it can).

    Parameters
    ----------
    fmt : str

    Returns
    -------
    str or None
    """
    conversions = 0
    for match in _CONVERSION.finditer(fmt):
        if match.group("bad") is not None:
            return f"'{fmt}': '%{match.group('bad')}' is not a conversion of a number (d, i, u, e, f, g, x, o)"
        if match.group("conv") != "%":
            conversions += 1
    if conversions > 1:
        return f"'{fmt}' has {conversions} conversions: a column takes one value"
    return None


class ThermoFormat:
    """The script's thermo_modify line, format and colname settings (reset by thermo_style).

    Attributes
    ----------
    style : str
        ``one``, ``multi`` or ``yaml`` (thermo_modify line).
    """

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        """A new thermo_style: LAMMPS's defaults again."""
        self.style = "one"
        self.format_line: list[str] = []
        self.format_int: str | None = None
        self.format_float: str | None = None
        self.columns: dict = {}    # int (1-based, negative from the end) or keyword -> C format
        self.names: dict = {}      # the same keys -> colname

    def modify(self, words: list[str], where=None) -> None:
        """Read one ``thermo_modify`` command (LAMMPS has accepted it already).

        Parameters
        ----------
        words : list of str
            The command's words after ``thermo_modify``, quotes removed.
        where : coupler.errors.Where, optional
            The script line, for errors.

        Raises
        ------
        ScriptError
            A format this module cannot write as LAMMPS would.
        """
        k = 0
        while k < len(words):
            key = words[k]
            if key in _OTHER_KEYWORDS:
                k += 1 + _OTHER_KEYWORDS[key]
            elif key == "line" and k + 1 < len(words):
                self.style = words[k + 1]
                k += 2
            elif key == "colname" and k + 1 < len(words):
                if words[k + 1] == "default":
                    self.names.clear()
                    k += 2
                else:
                    _set_last(self.names, _column_key(words[k + 1]), words[k + 2] if k + 2 < len(words) else "")
                    k += 3
            elif key == "format" and k + 1 < len(words):
                if words[k + 1] == "none":
                    self.format_line, self.format_int, self.format_float = [], None, None
                    self.columns.clear()
                    k += 2
                    continue
                which, fmt = words[k + 1], words[k + 2] if k + 2 < len(words) else ""
                formats = fmt.split() if which == "line" else [fmt]
                for one in formats:
                    why = check_c_format(one)
                    if why is not None:
                        raise ScriptError(f"thermo_modify format {which}: {why}", where)
                if which == "line":
                    self.format_line = formats
                elif which == "int":
                    self.format_int = fmt
                elif which == "float":
                    self.format_float = fmt
                else:
                    _set_last(self.columns, _column_key(which), fmt)
                k += 3
            else:   # LAMMPS refused anything else at this line already
                k += 1

    def _column_formats(self, values: dict) -> list[str]:
        """Each column's C format, in LAMMPS's order of precedence."""
        floats, ints = _DEFAULTS.get(self.style, _DEFAULTS["one"])
        out = []
        for i, (header, value) in enumerate(values.items()):
            own = self._lookup(self.columns, i, header, len(values))
            line = self.format_line[i] if i < len(self.format_line) else None
            if own is not None:
                out.append(own)
            elif _integer(value):
                out.append(self.format_int or line or ints)
            else:
                out.append(self.format_float or line or floats)
        return out

    @staticmethod
    def _lookup(table: dict, i: int, header: str, n: int):
        """The setting of column i (0-based) of n: the last given of its number, its number
        from the end and its keyword (LAMMPS keeps one per column, the last one set)."""
        found = None
        for key, setting in table.items():
            if key in (i + 1, i - n, _keyword(header)):
                found = setting
        return found

    def header(self, values: dict) -> str | None:
        """The header LAMMPS prints when a run starts (None: style multi prints none).

        Parameters
        ----------
        values : dict
            Header -> value, from ``Engine.thermo_now``.

        Returns
        -------
        str or None
        """
        names = [self._lookup(self.names, i, h, len(values)) or h for i, h in enumerate(values)]
        if self.style == "multi":
            return None
        if self.style == "yaml":
            return "---\nkeywords: [" + "".join(f"'{name}', " for name in names) + "]\ndata:"
        return " ".join(("{:^11}" if _integer(v) else "{:^14}").format(name) for name, v in zip(names, values.values()))

    def line(self, values: dict, step: int, cpu: float) -> str:
        """One thermo line (several for style multi) of ``values``, without the final newline.

        Parameters
        ----------
        values : dict
            Header -> value (int for LAMMPS's integer keywords).
        step : int
            The state's step (style multi's banner).
        cpu : float
            Seconds since the run began (style multi's banner; 0 on a run's first line).

        Returns
        -------
        str
        """
        formats = self._column_formats(values)
        cells = [c_format(fmt, v) for fmt, v in zip(formats, values.values())]
        if self.style == "yaml":
            return "  - [" + "".join(cell + ", " for cell in cells) + "]"
        if self.style == "multi":
            text = _MULTI_HEADER.format(step, cpu)
            for i, (header, cell) in enumerate(zip(values, cells)):
                name = self._lookup(self.names, i, header, len(values)) or header
                text += ("\n" if i % 3 == 0 else "") + "{:<8} = {} ".format(name, cell)
            return text[:-1]
        return " ".join(cells)

    def footer(self) -> str | None:
        """What LAMMPS prints after a run's last line (yaml: the document's end; else None).

        Returns
        -------
        str or None
        """
        return "..." if self.style == "yaml" else None


def _column_key(word: str):
    """A thermo_modify column: its number (1-based; negative counts from the end) or keyword."""
    try:
        return int(word)
    except ValueError:
        return word


def _set_last(table: dict, key, value) -> None:
    """table[key] = value, moved to the end: the order the settings were given in."""
    table.pop(key, None)
    table[key] = value


def _keyword(header: str) -> str:
    """The thermo_style word of a column: c_/f_/v_ as written, else LAMMPS's keyword."""
    return header if header.startswith(("c_", "f_", "v_")) else thermo_keyword(header)


def _integer(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)
