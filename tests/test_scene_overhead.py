"""The default scene's fixed costs that were cut without changing what a run computes
(docs/profile_scene.md): the sinter fixes' global outputs (f_ID) are written into LAMMPS only
when a command can read them, and still hold the last accepted state's values after the run;
the checkpoint, restore and mechanics-input fingerprint share one sort of the local tags."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import REPO, run_sinter
from coupler.coupling_csv import read_coupling_rows
from coupler.engine import Engine


@pytest.mark.parametrize("commands, possible", [
    (["variable w equal 1.0", "variable coeff_restitution equal 0.5"], False),   # f_ inside a name
    (["variable p equal f_bottom[2]"], False),                                  # another fix
    (["variable p equal f_heat[1]"], True),
    (["variable t equal \"2*f_stagger[1]\""], True),
    (["variable a string f_he"], True),                                         # a prefix of heat
    (["variable id string heat", "variable p equal f_${id}[1]"], True),
    (["variable a string f", "variable b string _heat", "variable p equal ${a}${b}[1]"], True),
    (["variable a index 1", "print \"${a}heat\""], True),
    (["variable a index 1", "print \"${a} heat\""], False),
])
def test_global_reads_are_found_in_the_commands(commands, possible):
    """Every way a command can name f_heat or f_stagger -- directly, by a prefix a variable
    completes, or by a name assembled from substituted pieces -- counts as a possible reader;
    an f_ inside another word or another fix's f_ID does not."""
    with Engine() as eng:
        for line in commands:
            eng.command(line)
        assert eng.fix_reference_possible(["heat", "stagger"]) is possible


def test_a_command_line_variable_can_name_a_global():
    """``-var x f_heat[1]`` (LAMMPS's command line, no command) and then ``${x}`` in a command."""
    with Engine(args=["-var", "x", "f_heat[1]"]) as eng:
        eng.command("variable y equal 1.0")
        assert eng.fix_reference_possible(["heat"])
    with Engine(args=["-var", "x", "2.0"]) as eng:
        assert not eng.fix_reference_possible(["heat"])


def test_unread_global_outputs_hold_the_run_end_after_it(tmp_path):
    """A coupled run whose commands never read f_ID publishes them once, at its end: a print
    after the run reads the last accepted window's values, as coupling.csv records them
    (windows, iterations, mean temperature printed with 15 digits)."""
    text = (REPO / "tests" / "inputs" / "in.coupled_smoke").read_text()
    text += ('print "GLOBALS $(f_stagger[3]) $(f_stagger[1]) $(f_heat[1]:%.15g) $(f_current[1]:%.15g)" '
             'file globals.txt screen no\n')
    (tmp_path / "in.unread").write_text(text)
    result = run_sinter(tmp_path / "in.unread", "--out", tmp_path / "out", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    rows = read_coupling_rows(tmp_path / "out" / "coupling.csv")   # (bare column names)
    words = (tmp_path / "out" / "globals.txt").read_text().split()
    assert words[0] == "GLOBALS"
    windows, iterations, theta_mean = (float(w) for w in words[1:4])
    assert windows == len(rows) > 1
    assert iterations == float(rows[-1]["iterations"])
    assert theta_mean == pytest.approx(float(rows[-1]["theta_mean"]), rel=1e-14)
    assert np.isfinite(float(words[4]))


def test_global_outputs_in_a_fix_print_stay_published(tmp_path):
    """fix print is carried out by the coupler (its text reaches LAMMPS only in the print of each
    output step), and its f_ID still reads the accepted state's values from the first line on:
    f_stagger[3] (windows) is coupling.csv's row count at every printed step, f_heat[1] its mean
    temperature (the initial 300 K at the set-up's line)."""
    text = (REPO / "tests" / "inputs" / "in.coupled_smoke").read_text().replace(
        "run             20", 'fix counts all print 5 "$(step) $(f_stagger[3]) $(f_heat[1]:%.15g)" file counts.txt '
                              "screen no\nrun             20")
    (tmp_path / "in.printed").write_text(text)
    result = run_sinter(tmp_path / "in.printed", "--out", tmp_path / "out", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    rows = {int(r["step"]): r for r in read_coupling_rows(tmp_path / "out" / "coupling.csv")}
    printed = [line.split() for line in (tmp_path / "out" / "counts.txt").read_text().splitlines()
               if line and not line.startswith("#")]
    assert [int(p[0]) for p in printed] == [0, 5, 10, 15, 20]
    for step, windows, theta_mean in printed:
        assert float(windows) == sum(1 for s in rows if s <= int(step))
        expected = float(rows[int(step)]["theta_mean"]) if int(step) in rows else 300.0
        assert float(theta_mean) == pytest.approx(expected, rel=1e-14)
