"""thermo_modify format, colname and line in a coupled run (coupler/thermo_format.py,
docs/lammps_users.md sec. 1): the coupler's thermo lines are the characters LAMMPS prints.

References: the wheel's ``lmp`` itself -- one script whose blocks each set a thermo_style and
thermo_modify and print a ``run 0`` line of values known exactly (variables, the step, the atom
count), and a coupled run against the mechanics-only version of the same script.
"""
from __future__ import annotations

import re
import shlex

import pytest

from conftest import run_lmp, run_sinter
from coupler.errors import ScriptError
from coupler.thermo_format import ThermoFormat

# values LAMMPS prints exactly as Python holds them: the step, the atom count, the timestep,
# and equal-style variables of decimal literals (the same doubles)
VARIABLES = {"a": "1.2345678901234e-3", "b": "-98765.4321", "c": "42", "d": "6.02214076e23"}
CUSTOM = "thermo_style custom step atoms dt v_a v_b v_c v_d"
CUSTOM_VALUES = {"Step": 123456, "Atoms": 3, "Dt": 0.001, **{f"v_{k}": float(v) for k, v in VARIABLES.items()}}
ONE_VALUES = {"Step": 123456, "Temp": 0.0, "E_pair": 0.0, "E_mol": 0.0, "TotEng": 0.0, "Press": 0.0}

# (thermo_style, thermo_modify commands) of every block
CASES = [
    (CUSTOM, []),
    (CUSTOM, ["thermo_modify format float %12.6g"]),
    (CUSTOM, ['thermo_modify format int "%8d"']),
    (CUSTOM, ['thermo_modify format line "%5d %d %10.3e %g %g %.4f %e"']),
    (CUSTOM, ['thermo_modify format 3 "%20.12e" format v_b "b=%-12.4g" format -1 "%+.3E"']),
    # precedence: a column's own > float/int > line; the last setting of a column wins
    (CUSTOM, ['thermo_modify format line "%5d %d %10.3e %g %g %.4f %e" format float "%.3f" format 1 "%3d"',
              'thermo_modify format v_c "%7.1f" format 6 "%9.2f"']),
    (CUSTOM, ["thermo_modify colname 2 N colname v_a A format float %12.6g"]),
    (CUSTOM, ["thermo_modify format float %g colname v_a A", "thermo_modify format none colname default"]),
    (CUSTOM, ['thermo_modify format 4 "%6.2f%%"']),
    (CUSTOM, ["thermo_modify line yaml format float %.6g colname 1 S"]),
    (CUSTOM, ['thermo_modify line multi format 2 "%6d" colname dt h']),
    ("thermo_style one", ['thermo_modify format float "%.5g"']),
    # a new thermo_style forgets every thermo_modify
    ("thermo_style one", ["thermo_modify format float %g line yaml", CUSTOM]),
]


def _blocks(log: str) -> list[str]:
    """Each run's thermo text: between LAMMPS's memory line and its Loop time line."""
    out, current = [], None
    for line in log.splitlines():
        if line.startswith("Per MPI rank memory allocation"):
            current = []
        elif line.startswith("Loop time of"):
            out.append("\n".join(current))
            current = None
        elif current is not None:
            current.append(line)
    return out


@pytest.fixture(scope="module")
def printed(tmp_path_factory):
    """LAMMPS's thermo text of every case (one lmp run)."""
    root = tmp_path_factory.mktemp("thermo_format")
    lines = ["units si", "atom_style sphere", "region box block 0 1 0 1 0 1", "create_box 1 box",
             "create_atoms 1 single 0.2 0.5 0.5", "create_atoms 1 single 0.5 0.5 0.5",
             "create_atoms 1 single 0.8 0.5 0.5", "timestep 0.001", "reset_timestep 123456"]
    lines += [f"variable {k} equal {v}" for k, v in VARIABLES.items()]
    for style, modifies in CASES:
        lines += [style, *modifies, "run 0"]
    (root / "in.thermo").write_text("\n".join(lines) + "\n")
    result = run_lmp(root / "in.thermo", "-log", "log.lammps", "-screen", "none", cwd=root)
    assert result.returncode == 0, result.stdout[-2000:]
    blocks = _blocks((root / "log.lammps").read_text())
    assert len(blocks) == len(CASES)
    return blocks


@pytest.mark.parametrize("case", range(len(CASES)), ids=[" / ".join(m) or s for s, m in CASES])
def test_thermo_text_is_lammps(printed, case):
    """Header, line and footer of each block, character for character (style multi's banner:
    CPU 0, a run's first line; yaml's document end)."""
    style, modifies = CASES[case]
    fmt = ThermoFormat()
    values = CUSTOM_VALUES
    for command in [style, *modifies]:
        words = shlex.split(command)
        if words[0] == "thermo_style":
            fmt.reset()
            values = CUSTOM_VALUES if words[1] == "custom" else ONE_VALUES
        else:
            fmt.modify(words[1:])
    text = [fmt.header(values), fmt.line(values, 123456, 0.0), fmt.footer()]
    assert "\n".join(t for t in text if t is not None) == printed[case]


@pytest.mark.parametrize("words, why", [
    (["format", "float", "%g %g"], "2 conversions"),
    (["format", "2", "%s"], "'%s' is not a conversion of a number"),
    (["format", "line", "%d %d %q"], "'%q' is not a conversion"),
])
def test_formats_it_cannot_write_are_refused(words, why):
    """A format LAMMPS would hand to snprintf with one value but that does not take one (two
    conversions, a string, an unknown one) is bad input at its line, not a crash mid-run."""
    with pytest.raises(ScriptError, match=re.escape(why)):
        ThermoFormat().modify(words)


COUPLED = """units si
atom_style sphere
boundary f f f
region box block 0 1 0 1 0 1
create_box 1 box
create_atoms 1 single 0.5 0.5 0.5
set atom 1 diameter 0.1 density 2000
velocity all set 0.1 0 0
pair_style granular
pair_coeff * * hertz/material 1e6 0.3 0.3 damping coeff_restitution tangential linear_nohistory 1.0 0.5
comm_modify vel yes
fix nve all nve/sphere
timestep 1e-3
compute ke all ke
thermo_style custom step atoms time ke c_ke
thermo_modify format float %12.6g format 1 "%6d" colname c_ke KE format time "t=%-10.3e"
thermo 2
{sinter}
run 6
thermo_modify line yaml
run 2
thermo_modify line multi format none
run 2
"""
SINTER = "fix heat all sinter/thermal temperature 300 capacity 800 conductivity 20\nsinter/stagger dt 2e-3 dt_max 2e-3"


def test_coupled_run_prints_the_formatted_thermo_as_lmp(tmp_path):
    """A coupled run's log.lammps holds lmp's thermo text, run by run (one line with formats and a
    colname, yaml, multi), LAMMPS's own output of the set-ups left out whatever the style (its
    set-up thermo block would otherwise appear twice); only the CPU seconds differ."""
    (tmp_path / "in.plain").write_text(COUPLED.format(sinter=""))
    (tmp_path / "in.coupled").write_text(COUPLED.format(sinter=SINTER))
    plain = run_lmp(tmp_path / "in.plain", "-screen", "none", cwd=tmp_path)
    assert plain.returncode == 0, plain.stdout[-2000:]
    coupled = run_sinter(tmp_path / "in.coupled", "--out", tmp_path / "out", "--quiet", cwd=tmp_path)
    assert coupled.returncode == 0, coupled.stderr

    def runs(path):
        return [re.sub(r"CPU = +\S+ \(sec\)", "CPU = (sec)", b) for b in _blocks(path.read_text())]
    expected, got = runs(tmp_path / "log.lammps"), runs(tmp_path / "out" / "log.lammps")
    assert len(expected) == 3 and "t=2.000e-03" in expected[0] and "  - [" in expected[1]
    assert got == expected
