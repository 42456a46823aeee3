"""``sinter run`` as a user runs it (a subprocess: real exit status, real stderr), against the
wheel's own ``lmp`` where LAMMPS semantics are at stake.

Scripts: tests/inputs/ (static, for include/loop cases) and scripts written into tmp_path
by the tests (bad-input cases, so the failing line number is known).
"""
from __future__ import annotations

import json
import pathlib
import re

import numpy as np
import pytest

from conftest import INPUTS, granular_lines, read_dump, run_lmp, run_sinter, write_granular_script

from coupler.stagger import coupling_columns
from fixes.registry import styles
from coupler.coupling_csv import read_coupling_rows

# issue 2's list of summary.json keys
SUMMARY_KEYS = {"script", "effects", "ranks", "wall_seconds", "lammps_steps", "coupling_steps",
                "iterations", "rejections", "timings", "exit"}
ERROR_LINE = re.compile(r"^(?P<file>.+?):(?P<line>\d+): (?P<message>.+)$")


def summary(out_dir: pathlib.Path) -> dict:
    return json.loads((out_dir / "summary.json").read_text())


# ---- same state as lmp ----------------------------------------------------------------------
@pytest.mark.parametrize("override", [[], ["-var", "N", "120"]], ids=["defaults", "var-N-120"])
def test_plain_script_final_state_equals_lmp(tmp_path, override):
    """The same library runs the same commands in the same order on one rank, so the final
    positions and velocities are bitwise equal (==): any difference would mean the runner
    changed or reordered a command. The dump prints %.17g, which round-trips a double."""
    script = tmp_path / "in.plain"
    lines = granular_lines(n=200)
    lines.insert(0, "variable N index 200")
    lines = [line.replace("random 200 ", "random ${N} ") for line in lines]
    script.write_text("\n".join(lines + [
        "run 400",
        "write_dump all custom final.dump id x y z vx vy vz omegax omegay omegaz "
        "modify sort id format float %.17g",
    ]) + "\n")
    (tmp_path / "lmp").mkdir()
    lmp = run_lmp(script, *override, cwd=tmp_path / "lmp")
    assert lmp.returncode == 0, lmp.stdout[-2000:]
    sinter = run_sinter(script, "--out", tmp_path / "sinter", "--quiet", *override, cwd=tmp_path)
    assert sinter.returncode == 0, sinter.stderr
    ours, theirs = read_dump(tmp_path / "sinter" / "final.dump"), read_dump(tmp_path / "lmp" / "final.dump")
    assert len(ours["id"]) == (120 if override else 200)
    for name in ("id", "x", "y", "z", "vx", "vy", "vz", "omegax", "omegay", "omegaz"):
        assert np.array_equal(ours[name], theirs[name]), name
    result = summary(tmp_path / "sinter")
    assert SUMMARY_KEYS <= set(result)
    assert result["exit"] == "ok" and result["effects"] == [] and result["ranks"] == 1
    assert result["lammps_steps"] == 400 and result["coupling_steps"] == 0


def test_outputs_default_to_runs_name(tmp_path):
    script = write_granular_script(tmp_path / "in.tiny_default", steps=10, n=30)
    proc = run_sinter(script, "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    run_dir = tmp_path / "runs" / "tiny_default"
    for name in ("summary.json", "log.lammps", "final.dump"):
        assert (run_dir / name).is_file(), name
    assert not (tmp_path / "final.dump").exists() and not (tmp_path / "log.lammps").exists()


# ---- include, loops, jump -------------------------------------------------------------------
def test_include_resolves_against_the_including_file_folder(tmp_path):
    """Run from another cwd: include_parts/system.in includes ../tiny_system.in and
    settings.in relative to its own folder."""
    proc = run_sinter(INPUTS / "in.include_relative", "--out", tmp_path / "out", "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "from_settings 7" in (tmp_path / "out" / "log.lammps").read_text()
    assert len(read_dump(tmp_path / "out" / "final.dump")["id"]) == 50


def lines_starting(text: str, prefix: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith(prefix)]


def test_label_jump_next_loops_run_like_lmp(tmp_path):
    proc = run_sinter(INPUTS / "in.loop", "--out", tmp_path / "sinter", "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    ours = (tmp_path / "sinter" / "log.lammps").read_text()
    assert lines_starting(ours, "loop body") == [f"loop body i={i}" for i in (1, 2, 3)]
    assert lines_starting(ours, "index body") == ["index body w=alpha", "index body w=beta"]
    assert lines_starting(ours, "after loops") == ["after loops step 30"]
    assert summary(tmp_path / "sinter")["lammps_steps"] == 30
    # lmp reads the same file (from its folder, where LAMMPS resolves include)
    lmp = run_lmp(INPUTS / "in.loop", "-log", tmp_path / "lmp.log", cwd=INPUTS)
    assert lmp.returncode == 0, lmp.stdout[-2000:]
    theirs = (tmp_path / "lmp.log").read_text()
    for prefix in ("loop body", "index body", "after loops"):
        assert lines_starting(ours, prefix) == lines_starting(theirs, prefix)


# ---- bad input: one line FILE:LINE: message, exit 2 -----------------------------------------
def assert_one_error_line(proc, file: pathlib.Path, line: int | None, *fragments: str) -> str:
    """One non-empty stderr line ``FILE:LINE: message`` naming ``file`` (absolute, or relative
    to the cwd the run was launched in) and ``line``; ``line`` None (a missing script): any
    line number, or none. Exit status 2 and no traceback anywhere. Returns the message."""
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout
    lines = [text for text in proc.stderr.splitlines() if text.strip()]
    assert len(lines) == 1, proc.stderr
    match = ERROR_LINE.match(lines[0])
    if line is None and not match:
        match = re.match(r"^(?P<file>.+?): (?P<message>.+)$", lines[0])
    assert match, lines[0]
    assert (proc.launch_dir / match["file"]).resolve() == file.resolve(), lines[0]
    if line is not None:
        assert int(match["line"]) == line, lines[0]
    for fragment in fragments:
        assert fragment in match["message"], lines[0]
    return match["message"]


def assert_failed_summary(out_dir: pathlib.Path, message_fragment: str) -> None:
    result = summary(out_dir)
    assert SUMMARY_KEYS <= set(result)
    assert result["exit"] != "ok" and message_fragment in result["exit"]


def script_with(tmp_path: pathlib.Path, bad: str, before: list[str] | None = None,
                after: list[str] | None = None) -> tuple[pathlib.Path, int]:
    """tiny system + ``before`` + the bad line + ``after``; returns the script and the bad line's number."""
    lines = granular_lines(n=30) + list(before or [])
    lines.append(bad)
    number = len(lines)
    lines += list(after or []) + ["run 10"]
    script = tmp_path / "in.bad"
    script.write_text("\n".join(lines) + "\n")
    return script, number


ELECTRODES = ["fix bottom all wall/gran granular hertz/material 1e6 0.3 0.3 tangential linear_nohistory 1.0 0.5 "
              "zplane 0 NULL contacts",
              "fix top all wall/gran granular hertz/material 1e6 0.3 0.3 tangential linear_nohistory 1.0 0.5 "
              "zplane NULL 2 contacts"]
THERMAL = "fix heat all sinter/thermal temperature 300 capacity 800 conductivity 20"
ELECTRIC = "fix current all sinter/electric model zohdi electrode bottom 1e4 electrode top 0 absorption 0.5 sigma {}"

BAD_SINTER_LINES = {
    "unknown-style": ("fix x all sinter/nosuchstyle 1 2", [], [], ("sinter/nosuchstyle",)),
    "unknown-keyword": (THERMAL + " bogus 3", [], [], ("bogus",)),
    "malformed-value": (ELECTRIC.format("abc"), ELECTRODES, [THERMAL], ("sigma", "abc")),
    "missing-value": (ELECTRIC.format(""), ELECTRODES, [THERMAL], ("sigma",)),
}


@pytest.mark.parametrize("case", sorted(BAD_SINTER_LINES))
def test_bad_sinter_line(tmp_path, case):
    bad, before, after, fragments = BAD_SINTER_LINES[case]
    script, line = script_with(tmp_path, bad, before, after)
    proc = run_sinter(script, "--out", tmp_path / "out", "--quiet", cwd=tmp_path)
    message = assert_one_error_line(proc, script, line, *fragments)
    assert_failed_summary(tmp_path / "out", message)


def test_lammps_error_names_its_line(tmp_path):
    script, line = script_with(tmp_path, "fix broken all no_such_fix_style 1 2")
    proc = run_sinter(script, "--out", tmp_path / "out", "--quiet", cwd=tmp_path)
    message = assert_one_error_line(proc, script, line, "Unrecognized fix style 'no_such_fix_style'")
    assert_failed_summary(tmp_path / "out", message)


def test_lammps_error_inside_an_include_names_the_include_and_its_line(tmp_path):
    included = tmp_path / "parts" / "settings.in"
    included.parent.mkdir()
    included.write_text("# settings\nvariable fine equal 1\n\nfix broken all no_such_fix_style\n")
    script, _ = script_with(tmp_path, "include parts/settings.in")
    proc = run_sinter(script, "--out", tmp_path / "out", "--quiet", cwd=tmp_path)
    message = assert_one_error_line(proc, included, 4, "Unrecognized fix style")
    assert_failed_summary(tmp_path / "out", message)


def test_missing_include_file(tmp_path):
    script, line = script_with(tmp_path, "include parts/nowhere.in")
    proc = run_sinter(script, "--out", tmp_path / "out", "--quiet", cwd=tmp_path)
    message = assert_one_error_line(proc, script, line, "nowhere.in")
    assert_failed_summary(tmp_path / "out", message)


def test_missing_read_data_file(tmp_path):
    script = tmp_path / "in.read_data"
    script.write_text("units si\natom_style sphere\n\nread_data data/nowhere.data\nrun 1\n")
    proc = run_sinter(script, "--out", tmp_path / "out", "--quiet", cwd=tmp_path)
    message = assert_one_error_line(proc, script, 4, "nowhere.data")
    assert_failed_summary(tmp_path / "out", message)


def test_missing_script(tmp_path):
    script = tmp_path / "in.does_not_exist"
    proc = run_sinter(script, "--out", tmp_path / "out", "--quiet", cwd=tmp_path)
    message = assert_one_error_line(proc, script, None, "no such input script")
    assert_failed_summary(tmp_path / "out", "no such input script")
    assert message


def test_jump_to_another_file_is_refused(tmp_path):
    proc = run_sinter(INPUTS / "in.jump_elsewhere", "--out", tmp_path / "out", "--quiet", cwd=tmp_path)
    assert_one_error_line(proc, INPUTS / "in.jump_elsewhere", 3, "jump to another file", "include")
    assert_failed_summary(tmp_path / "out", "jump to another file")


# ---- coupled smoke test ---------------------------------------------------------------------
def test_coupled_electric_thermal_smoke(tmp_path):
    proc = run_sinter(INPUTS / "in.coupled_smoke", "--out", tmp_path / "out", "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    result = summary(tmp_path / "out")
    assert SUMMARY_KEYS <= set(result)
    assert result["exit"] == "ok"
    assert result["effects"] == ["current", "joule_heating", "conduction"]
    assert result["coupling_steps"] >= 1 and result["lammps_steps"] == 20
    rows = read_coupling_rows(tmp_path / "out" / "coupling.csv")
    # the header is the coupler's columns and those the two fixes of the script declare
    assert list(rows[0]) == coupling_columns([styles()["electric"], styles()["thermal"]])
    assert len(rows) == result["coupling_steps"]
    last = rows[-1]
    assert float(last["time"]) == pytest.approx(20 * 1e-4, rel=1e-12)
    assert int(last["contacts"]) > 0
    # maximum principle of eq 42: every J between the electrode values 0 and 1e4
    assert 0.0 < float(last["current_mean"]) < 1e4
    # Joule heat only adds energy; the bottom layer is held at 300 K
    assert float(last["theta_min"]) == 300.0 and float(last["theta_max"]) > 300.0
