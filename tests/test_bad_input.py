"""The bad-input promise, case by case (issue 15): a malformed script stops with ONE line
``SCRIPT:LINE: message`` (or ``--OPTION ...`` for a bad option), the expected exit status (2 for
bad input), no traceback, and summary.json saying why. Every case runs in this process through
the runner (conftest's in-process helper), on a 30-sphere system, so the suite stays fast.

A case is (name, the bad line, lines before it, lines after it, fragment of the message). The
bad line's number is counted by the builder, so the test checks that the error names it.
"""
from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from conftest import granular_lines

LINE = re.compile(r"^(?P<file>.+?):(?P<line>\d+): (?P<message>.+)$")
MODEL = "hertz/material 1e6 0.3 0.3 damping coeff_restitution tangential linear_nohistory 1.0 0.5"
SOFT = "zohdi 1e7 0.3 2.0 damping coeff_restitution tangential linear_nohistory 1.0 0.1"
ELECTRODES = [f"fix bottom all wall/gran granular {MODEL} zplane 0 NULL contacts",
              f"fix top all wall/gran granular {MODEL} zplane NULL 2 contacts"]
THERMAL = "fix heat all sinter/thermal temperature 300 capacity 800 conductivity 20"
ELECTRIC = "fix current all sinter/electric model zohdi electrode bottom 1e4 electrode top 0 absorption 0.5 sigma 1e6"
KIRCHHOFF = "fix current all sinter/electric model kirchhoff anode bottom cathode top current 1 sigma 1e6"
SOFT_SCENE = ["pair_style granular/soften", f"pair_coeff * * {SOFT}", "unfix walls_z",
              f"fix bottom all wall/gran/soften {SOFT} zplane 0 NULL contacts",
              "unfix walls_x", "unfix walls_y"]
SOFTEN = "fix soft all sinter/soften law zohdi theta_star 500"
BOND = "fix bonds all sinter/bond eps_star 0.1 K_b 1e5"
E, T = ELECTRODES + [THERMAL], ELECTRODES    # before-lists: electrodes (+ thermal)
PLATEN = ["variable pz equal 0.0", "region top plane 0 0 2 0 0 -1 side in move NULL NULL v_pz units box",
          f"fix platen all wall/gran/region granular {MODEL} region top contacts", "variable F equal 100"]
PRESS = "fix press all sinter/press wall platen move pz direction -z force v_F speed 0.1 response 0.01"


SUPPLY_BEFORE = ELECTRODES + [THERMAL, KIRCHHOFF, "variable I equal 1", "variable T equal 300", "group few id 1:5"]
TOOL_BEFORE = ELECTRODES + ["fix heat all sinter/thermal temperature 300 capacity 800 conductivity 20 "
                             "wall top conduct 300 50", KIRCHHOFF]
TOOL = ("fix tool all sinter/tooling thermal heat element tp role anode wall top capacity 1 length 0.01 "
        "area 1e-4 resistivity 1e-5")
PID = "fix psu all sinter/supply electric current current pid max_current 10 sensor group few setpoint v_T kp 1"


def press(change: str, remove: str = "") -> str:
    words = PRESS.replace(remove, " ").split() if remove else PRESS.split()
    return " ".join(words + change.split())


def thermal(extra: str) -> str:
    return f"{THERMAL} {extra}"


# name: (bad line, before, after, fragment)
CASES = {
    # ---- LAMMPS's own outputs and fixes in a coupled run (issue 18) ----------------------------
    "global-output-out-of-range": ("variable bad equal f_heat[7]", [THERMAL], [],
                                   "f_heat[7]: fix heat has 6 global values: [1] theta_mean (K)"),
    "stagger-global-out-of-range": ("thermo_style custom step f_stagger[9]", [THERMAL], [],
                                    "fix stagger has 8 global values"),
    "thermo-format-two-values": ('thermo_modify format float "%g %g"', [THERMAL], [],
                                 "thermo_modify format float: '%g %g' has 2 conversions: a column takes one value"),
    "time-dependent-mechanics-fix": ("run 5", [THERMAL, "fix dtr all dt/reset 10 NULL 1e-3 0.01"], [],
                                     "fix dtr dt/reset is time-dependent and acts on the mechanics"),
    "sinter-fix-inside-if": ('if "1 == 1" then "fix heat all sinter/thermal temperature 300 capacity 800 '
                             'conductivity 20"', [], [], "inside 'if ... then' and no sinter fix outside one"),
    # ---- sinter/supply --------------------------------------------------------------------
    "supply-gain-negative": (PID.replace("kp 1", "kp -1"), SUPPLY_BEFORE, [], "kp must be >= 0"),
    "supply-gains-zero": (PID.replace("kp 1", "kp 0"), SUPPLY_BEFORE, [], "needs a gain"),
    "supply-max-current-negative": (PID.replace("max_current 10", "max_current -10"), SUPPLY_BEFORE, [],
                                    "max_current must be > 0"),
    "supply-max-voltage-zero": ("fix psu all sinter/supply electric current current v_I max_voltage 0",
                                SUPPLY_BEFORE, [], "max_voltage must be > 0"),
    "supply-pid-without-range": (PID.replace(" max_current 10", ""), SUPPLY_BEFORE, [], "needs max_current"),
    "supply-sensor-group-missing": (PID.replace("group few", "group nowhere"), SUPPLY_BEFORE, [],
                                    "sensor group nowhere does not exist"),
    "supply-sensor-wall-missing": (PID.replace("group few", "wall nowall"), SUPPLY_BEFORE, [],
                                   "sensor wall nowall is not a wall fix"),
    "supply-setpoint-missing": (PID.replace("v_T", "v_nothing"), SUPPLY_BEFORE, [], "setpoint v_nothing"),
    "supply-programme-missing": ("fix psu all sinter/supply electric current current v_nothing",
                                 SUPPLY_BEFORE, [], "current v_nothing"),
    "supply-electric-missing": (PID.replace("electric current", "electric nofix"), SUPPLY_BEFORE, [],
                                "electric nofix is not a sinter/electric fix"),
    "supply-pulse-negative": (PID + " pulse 0.012 -0.002", SUPPLY_BEFORE, [], "pulse off time must be >= 0"),
    "supply-zohdi-voltage": ("fix psu all sinter/supply electric current voltage v_I", E + [ELECTRIC,
                             "variable I equal 1"], [], "model zohdi"),
    "supply-gains-without-pid": ("fix psu all sinter/supply electric current current v_I kp 1", SUPPLY_BEFORE,
                                 [], "belong to 'current pid'"),
    # ---- sinter/tooling -------------------------------------------------------------------
    "tooling-capacity-negative": (TOOL.replace("capacity 1", "capacity -1"), TOOL_BEFORE, [], "capacity must be > 0"),
    "tooling-emissivity-above-one": (TOOL + " emissivity 1.5 radiating_area 1", TOOL_BEFORE, [],
                                     "emissivity must be <= 1"),
    "tooling-emissivity-alone": (TOOL + " emissivity 0.5", TOOL_BEFORE, [], "go together"),
    "tooling-wall-not-conducting": (TOOL.replace("wall top", "wall bottom"), TOOL_BEFORE, [],
                                    "must be a 'wall bottom conduct T Kw'"),
    "tooling-thermal-missing": (TOOL.replace("thermal heat", "thermal nothing"), TOOL_BEFORE, [],
                                "thermal nothing is not a sinter/thermal fix"),
    "tooling-two-anodes": (TOOL + TOOL[TOOL.index(" element"):].replace("tp", "tq"), TOOL_BEFORE, [],
                           "two elements with role anode"),
    "tooling-no-resistivity": (TOOL.replace(" resistivity 1e-5", ""), TOOL_BEFORE, [], "resistivity RHO or material"),
    "tooling-unknown-material": (TOOL.replace("resistivity 1e-5", "material unobtainium"), TOOL_BEFORE, [],
                                 "unobtainium"),
    "supply-tooling-missing": ("fix psu all sinter/supply electric current current v_I tooling notool",
                               SUPPLY_BEFORE, [], "tooling notool is not a sinter/tooling fix"),
    "electric-film-negative": (KIRCHHOFF + " film -1", ELECTRODES + [THERMAL], [], "film must be >= 0"),
    # ---- sinter/press ---------------------------------------------------------------------
    "press-response-zero": (press("", "response 0.01") + " response 0", PLATEN, [], "response must be > 0"),
    "press-response-negative": (press("", "response 0.01") + " response -1", PLATEN, [], "response must be > 0"),
    "press-integral-zero": (press("integral 0"), PLATEN, [], "integral must be > 0"),
    "press-speed-negative": (press("", "speed 0.1") + " speed -0.1", PLATEN, [], "speed must be > 0"),
    "press-stiffness-negative": (press("stiffness -5"), PLATEN, [], "stiffness must be >= 0"),
    "press-no-speed": (press("", "speed 0.1"), PLATEN, [], "missing keyword speed"),
    "press-two-targets": (press("pressure v_F area 1"), PLATEN, [], "exactly one target"),
    "press-pressure-no-area": (press("pressure v_F", "force v_F"), PLATEN, [], "needs 'area"),
    "press-target-not-variable": (press("force 100", "force v_F"), PLATEN, [], "equal-style variable v_NAME"),
    "press-target-missing": (press("force v_nothing", "force v_F"), PLATEN, [], "force v_nothing"),
    "press-move-missing": (press("move nothing", "move pz"), PLATEN, [], "move v_nothing"),
    "press-wall-missing": (press("wall nowall", "wall platen"), PLATEN, [], "wall nowall is not a wall fix"),
    "press-wall-not-region": (press("wall bottom", "wall platen"), PLATEN + ELECTRODES, [], "not a region wall"),
    "press-velocity-without-mode": (press("velocity v_F"), PLATEN, [], "give 'mode v_M'"),
    "press-mode-missing": (press("mode v_nothing"), PLATEN, [], "mode v_nothing"),
    # ---- sinter/thermal -------------------------------------------------------------------
    "thermal-no-temperature": ("fix heat all sinter/thermal capacity 800 conductivity 20", [], [], "temperature"),
    "thermal-no-capacity": ("fix heat all sinter/thermal temperature 300 conductivity 20", [], [], "capacity"),
    "thermal-no-conductivity": ("fix heat all sinter/thermal temperature 300 capacity 800", [], [], "conductivity"),
    "thermal-temperature-inf": ("fix heat all sinter/thermal temperature inf capacity 800 conductivity 20", [], [],
                                "finite"),
    "thermal-temperature-negative": ("fix heat all sinter/thermal temperature -5 capacity 800 conductivity 20",
                                     [], [], ">= 0"),
    "thermal-temperature-nan": ("fix heat all sinter/thermal temperature nan capacity 800 conductivity 20", [], [],
                                "number"),
    "thermal-capacity-zero": ("fix heat all sinter/thermal temperature 300 capacity 0 conductivity 20", [], [],
                              "capacity"),
    "thermal-capacity-inf": ("fix heat all sinter/thermal temperature 300 capacity inf conductivity 20", [], [],
                             "finite"),
    "thermal-capacity-text": ("fix heat all sinter/thermal temperature 300 capacity abc conductivity 20", [], [],
                              "abc"),
    "thermal-conductivity-negative": ("fix heat all sinter/thermal temperature 300 capacity 800 conductivity -1",
                                      [], [], "conductivity"),
    "thermal-unknown-keyword": (thermal("bogus 3"), [], [], "bogus"),
    "thermal-law-unknown": (thermal("law sideways"), [], [], "law"),
    "thermal-wall-not-a-fix": (thermal("wall nowhere fixed 300"), [], [], "nowhere"),
    "thermal-wall-kind": (thermal("wall bottom warm 300"), T, [], "wall condition"),
    "thermal-wall-temperature-missing": (thermal("wall bottom fixed"), T, [], "wall temperature"),
    "thermal-solver-unknown": (thermal("solver magic"), [], [], "solver"),
    "thermal-preconditioner-unknown": (thermal("preconditioner amg"), [], [], "preconditioner"),
    "thermal-too-many-types": ("fix heat all sinter/thermal temperature 300 capacity 800 900 conductivity 20",
                               [], [], "1 atom type"),
    "thermal-group-missing": ("fix heat ghosts sinter/thermal temperature 300 capacity 800 conductivity 20",
                              [], [], "group ghosts does not exist"),
    "thermal-twice": (THERMAL.replace("heat", "heat2"), [THERMAL], [], "second sinter/thermal"),
    # ---- sinter/electric ------------------------------------------------------------------
    "electric-no-sigma": (ELECTRIC.replace(" sigma 1e6", ""), T, [THERMAL], "sigma"),
    "electric-sigma-inf": (ELECTRIC.replace("sigma 1e6", "sigma inf"), T, [THERMAL], "finite"),
    "electric-sigma-negative": (ELECTRIC.replace("sigma 1e6", "sigma -1"), T, [THERMAL], "sigma"),
    "electric-sigma-text": (ELECTRIC.replace("sigma 1e6", "sigma abc"), T, [THERMAL], "abc"),
    "electric-sigma-too-many": (ELECTRIC.replace("sigma 1e6", "sigma 1e6 2e6 3e6"), E, [], "3 values"),
    "electric-model-unknown": (ELECTRIC.replace("model zohdi", "model ohm"), T, [THERMAL], "model"),
    "electric-no-electrode": ("fix current all sinter/electric model zohdi absorption 0.5 sigma 1e6", T, [THERMAL],
                              "electrode"),
    "electric-electrode-no-current": ("fix current all sinter/electric model zohdi electrode bottom absorption 0.5 "
                                      "sigma 1e6", T, [THERMAL], "electrode current"),
    "electric-electrode-inf": (ELECTRIC.replace("bottom 1e4", "bottom inf"), T, [THERMAL], "finite"),
    "electric-absorption-high": (ELECTRIC.replace("absorption 0.5", "absorption 2"), T, [THERMAL], "absorption"),
    "electric-absorption-missing": (ELECTRIC.replace("absorption 0.5 ", ""), T, [THERMAL], "absorption"),
    "electric-same-wall-twice": (ELECTRIC.replace("electrode top 0", "electrode bottom 0"), T, [THERMAL],
                                 "two electrodes"),
    "electric-wall-not-a-fix": (ELECTRIC.replace("electrode top", "electrode lid"), T, [THERMAL], "lid"),
    "electric-wall-no-contacts": (f"fix bottom all wall/gran granular {MODEL} zplane 0 NULL", [ELECTRODES[1]],
                                  [ELECTRIC, THERMAL], "contacts"),
    "electric-joule-without-thermal": (ELECTRIC, T, [], "temperature field"),
    "electric-twice": (ELECTRIC.replace("current all", "current2 all"), E + [ELECTRIC], [], "second sinter/electric"),
    "electric-solver-unknown": (ELECTRIC + " solver magic", T, [THERMAL], "solver"),
    "electric-preconditioner-unknown": (ELECTRIC + " preconditioner amg", T, [THERMAL], "preconditioner"),
    "electric-rtol-zero": (ELECTRIC + " rtol 0", T, [THERMAL], "rtol"),
    "electric-circuit-unknown": (ELECTRIC + " circuit maybe", T, [THERMAL], "circuit"),
    "electric-sigma-law-unknown": (ELECTRIC + " sigma_law wild", T, [THERMAL], "sigma_law"),
    "electric-sigma-law-table-odd": (ELECTRIC + " sigma_law table 300 1 400", T, [THERMAL], "pairs"),
    "electric-sigma-law-table-decreasing": (ELECTRIC + " sigma_law table 400 1 300 2", T, [THERMAL], "increasing"),
    "electric-sigma-law-sigmoid-short": (ELECTRIC + " sigma_law sigmoid 500", T, [THERMAL], "K1"),
    "electric-group-missing": (ELECTRIC.replace("current all", "current ghosts"), E, [], "group ghosts"),
    "kirchhoff-no-cathode": ("fix current all sinter/electric model kirchhoff anode bottom current 1 sigma 1e6",
                             T, [THERMAL], "cathode"),
    "kirchhoff-current-and-voltage": (KIRCHHOFF + " voltage 3", T, [THERMAL], "exactly one"),
    "kirchhoff-no-supply": (KIRCHHOFF.replace(" current 1", ""), T, [THERMAL], "exactly one"),
    "kirchhoff-with-electrode": (KIRCHHOFF + " electrode bottom 1", T, [THERMAL], "not 'electrode'"),
    "kirchhoff-anode-is-cathode": (KIRCHHOFF.replace("cathode top", "cathode bottom"), T, [THERMAL],
                                   "two electrodes"),
    "kirchhoff-sweep": (KIRCHHOFF + " solver sweep", T, [THERMAL], "sweep"),
    "kirchhoff-current-negative": (KIRCHHOFF.replace("current 1", "current -1"), T, [THERMAL], "current"),
    "zohdi-with-anode": (ELECTRIC + " anode bottom", T, [THERMAL], "kirchhoff"),
    # ---- sinter/soften ----------------------------------------------------------------------
    "soften-no-law": ("fix soft all sinter/soften", SOFT_SCENE + [THERMAL], [], "law"),
    "soften-law-unknown": ("fix soft all sinter/soften law melt", SOFT_SCENE + [THERMAL], [], "law"),
    "soften-theta-star-zero": ("fix soft all sinter/soften law zohdi theta_star 0", SOFT_SCENE + [THERMAL], [],
                               "theta_star"),
    "soften-theta-star-inf": ("fix soft all sinter/soften law zohdi theta_star inf", SOFT_SCENE + [THERMAL], [],
                              "finite"),
    "soften-theta-star-missing": ("fix soft all sinter/soften law zohdi", SOFT_SCENE + [THERMAL], [], "theta_star"),
    "soften-kmin-zero": (SOFTEN + " kmin_ratio 0", SOFT_SCENE + [THERMAL], [], "kmin_ratio"),
    "soften-kmin-above-one": (SOFTEN + " kmin_ratio 2", SOFT_SCENE + [THERMAL], [], "kmin_ratio"),
    "soften-table-zero-factor": ("fix soft all sinter/soften law table 300 1 600 0", SOFT_SCENE + [THERMAL], [],
                                 "(0, 1]"),
    "soften-table-decreasing": ("fix soft all sinter/soften law table 600 1 300 0.5", SOFT_SCENE + [THERMAL], [],
                                "increasing"),
    "soften-type-without-law": (SOFTEN + " type 1", SOFT_SCENE + [THERMAL], [], "law"),
    "soften-type-range-bad": (SOFTEN + " type 0 law zohdi theta_star 400", SOFT_SCENE + [THERMAL], [], "type"),
    "soften-arrhenius-missing": ("fix soft all sinter/soften law arrhenius theta_ref 500", SOFT_SCENE + [THERMAL],
                                 [], "activation"),
    "soften-second-default-law": (SOFTEN + " law zohdi theta_star 400", SOFT_SCENE + [THERMAL], [], "second"),
    "soften-without-thermal": (SOFTEN, SOFT_SCENE, [], "temperature"),
    "soften-plain-pair-style": ("pair_style granular", [], [THERMAL, SOFTEN], "granular/soften"),
    "soften-iterations-one": ("sinter/stagger iterations 1", ["SOFT", THERMAL, SOFTEN], [], "iterations 1"),
    # ---- sinter/bond ------------------------------------------------------------------------
    "bond-no-eps-star": ("fix bonds all sinter/bond K_b 1e5", [THERMAL], [], "eps_star"),
    "bond-eps-star-above-one": ("fix bonds all sinter/bond eps_star 2 K_b 1e5", [THERMAL], [], "eps_star"),
    "bond-no-stiffness": ("fix bonds all sinter/bond eps_star 0.1", [THERMAL], [], "K_b"),
    "bond-stiffness-negative": ("fix bonds all sinter/bond eps_star 0.1 K_b -1", [THERMAL], [], "K_b"),
    "bond-rupture-zero": (BOND + " rupture 0", [THERMAL], [], "rupture"),
    "bond-p-zero": (BOND + " p 0", [THERMAL], [], "p"),
    "bond-soften-not-a-fix": (BOND + " soften nosuch", [THERMAL], [], "nosuch"),
    "bond-unknown-keyword": (BOND + " glue 3", [THERMAL], [], "glue"),
    # ---- sinter/stagger ---------------------------------------------------------------------
    "stagger-scheme": ("sinter/stagger scheme newton", [THERMAL], [], "scheme"),
    "stagger-tol-zero": ("sinter/stagger tol 0", [THERMAL], [], "tol"),
    "stagger-tol-inf": ("sinter/stagger tol inf", [THERMAL], [], "finite"),
    "stagger-iterations-zero": ("sinter/stagger iterations 0", [THERMAL], [], "iterations"),
    "stagger-iterations-fraction": ("sinter/stagger iterations 1.5", [THERMAL], [], "integer"),
    "stagger-dt-above-max": ("sinter/stagger dt 0.01 dt_max 0.001", [THERMAL], [], "exceeds dt_max"),
    "stagger-dt-max-inf": ("sinter/stagger dt_max inf", [THERMAL], [], "finite"),
    "stagger-dt-min-above-max": ("sinter/stagger dt_min 0.01 dt_max 0.001", [THERMAL], [], "dt_min"),
    "stagger-phi-above-one": ("sinter/stagger phi 2", [THERMAL], [], "phi"),
    "stagger-current-mode": ("sinter/stagger current sometimes", [THERMAL], [], "current"),
    "stagger-growth-below-one": ("sinter/stagger growth 0.5", [THERMAL], [], "growth"),
    "stagger-relax-zero": ("sinter/stagger relax 0", [THERMAL], [], "relax"),
    "stagger-unknown-keyword": ("sinter/stagger speed 3", [THERMAL], [], "speed"),
    "stagger-predictor-unknown": ("sinter/stagger predictor quartic", [THERMAL], [], "predictor must be one of"),
    "stagger-predictor-missing": ("sinter/stagger tol 1e-3 predictor", [THERMAL], [], "predictor"),
    "stagger-early-reject-word": ("sinter/stagger early_reject maybe", [THERMAL], [], "early_reject must be one of"),
    "stagger-predictor-explicit": ("sinter/stagger scheme explicit predictor linear", [THERMAL], [],
                                   "predictor linear needs scheme implicit"),
    "stagger-missing-value": ("sinter/stagger tol", [THERMAL], [], "tol"),
    # ---- sinter/measure ---------------------------------------------------------------------
    "measure-kind": ("sinter/measure lump z 0", [THERMAL], [], "measure"),
    "measure-axis": ("sinter/measure bulk w 0", [THERMAL], [], "axis"),
    "measure-hi-below-lo": ("sinter/measure slab z 1 0.5", [THERMAL], [], "must exceed"),
    "measure-area-zero": ("sinter/measure bulk z 0 area 0", [THERMAL], [], "area"),
    "measure-top-missing-variable": ("sinter/measure bulk z 0 top v_nothing", [THERMAL], [], "nothing"),
    "measure-unknown-keyword": ("sinter/measure bulk z 0 volume 3", [THERMAL], [], "volume"),
    # ---- sinter/checkpoint and restarts -----------------------------------------------------
    "checkpoint-without-fix": ("sinter/checkpoint every 0.001 file ck.restart", [], [], "needs a sinter fix"),
    "checkpoint-no-file": ("sinter/checkpoint every 0.001", [THERMAL], [], "every DT file NAME"),
    "checkpoint-every-zero": ("sinter/checkpoint every 0 file ck.restart", [THERMAL], [], "every"),
    "checkpoint-every-inf": ("sinter/checkpoint every inf file ck.restart", [THERMAL], [], "finite"),
    "checkpoint-unknown-keyword": ("sinter/checkpoint every 0.001 file ck.restart keep 3", [THERMAL], [], "keep"),
    "write-restart-missing-folder": ("write_restart /nonexistent/folder/x.restart", [THERMAL], [], "cannot write"),
    "write-restart-pattern": ("write_restart x.*.restart", [THERMAL], [], "one file name"),
    # ---- the runner's own commands and LAMMPS's input conventions ---------------------------
    "unknown-sinter-command": ("sinter/anneal 3", [], [], "unknown command"),
    "unknown-sinter-fix-style": ("fix x all sinter/nosuchstyle 1 2", [], [], "sinter/nosuchstyle"),
    "unbalanced-quotes": ('print "no end', [], [], "quotes"),
    "include-missing": ("include parts/nowhere.in", [], [], "nowhere.in"),
    "jump-elsewhere": ("jump other.in", [], [], "jump to another file"),
    "label-two-names": ("label a b", [], [], "label takes one name"),
    "if-without-then": ('if "1 > 0" print hello', [], [], "if takes"),
    "coupled-run-text": ("run many", [THERMAL], [], "expected a number"),
    "coupled-run-negative": ("run -5", [THERMAL], [], ">= 0"),
    "coupled-run-upto-behind": ("run 5 upto", [THERMAL, "run 10"], [], "already at step 10"),
    "coupled-run-every-not-multiple": ("run 10 every 3 NULL", [THERMAL], [], "multiple of M"),
    "coupled-run-start-after": ("run 10 start 5", [THERMAL], [], "start 5 is after"),
    "coupled-run-stop-before": ("run 10 stop 5", [THERMAL], [], "stop 5 is before"),
    "coupled-run-unknown-keyword": ("run 10 bogus", [THERMAL], [], "unknown or incomplete keyword 'bogus'"),
    "unfix-sinter-fix": ("unfix heat", [THERMAL], [], "unfix of a sinter fix"),
    "clear-in-coupled": ("clear", [THERMAL], [], "clear is not supported"),
    "undefined-variable-in-sinter-line": ("fix heat all sinter/thermal temperature ${nothing} capacity 800 "
                                          "conductivity 20", [], [], "nothing"),
    "huge-create-atoms": ("create_atoms 1 random 2000000000 7 NULL", [], [], "refused before LAMMPS allocates"),
    "lammps-unknown-fix-style": ("fix broken all no_such_fix_style 1 2", [], [], "no_such_fix_style"),
    "lammps-bad-pair-coeff": ("pair_coeff * * hertz/material", [], [], ""),
    "lammps-write-data-missing-folder": ("write_data /nonexistent/folder/x.data", [], [], "x.data"),
    # after this error LAMMPS answers None to extract_global: the summary's totals must not raise
    "lammps-error-before-the-sinter-fix": ("lattice sq 0.1", [], [THERMAL], "Lattice style incompatible"),
    "lammps-error-before-the-sinter-fix-no-fix": ("lattice sq 0.1", [], [], "Lattice style incompatible"),
}


def build(tmp_path: Path, bad: str, before, after) -> tuple[Path, int]:
    """The tiny system + ``before`` + the bad line + ``after`` + a run; a "SOFT" in ``before``
    makes the system's contacts the plugin's (softenable), and the first pair_style line the bad
    one if ``bad`` is a pair_style."""
    lines = granular_lines(n=30)
    if "SOFT" in before:
        before = [b for b in before if b != "SOFT"]
        lines = [line.replace("pair_style granular", "pair_style granular/soften").replace(
            "wall/gran granular", "wall/gran/soften").replace(MODEL, SOFT) for line in lines]
    if bad.startswith("pair_style"):   # replaces the system's own
        index = next(k for k, line in enumerate(lines) if line.startswith("pair_style"))
        lines[index] = bad
        script = tmp_path / "in.test"
        script.write_text("\n".join(lines + list(before) + list(after) + ["run 10"]) + "\n")
        return script, index + 1
    lines += list(before)
    lines.append(bad)
    number = len(lines)
    lines += list(after) + ["run 10"]
    tmp_path.mkdir(parents=True, exist_ok=True)
    script = tmp_path / "in.test"
    script.write_text("\n".join(lines) + "\n")
    return script, number


def run(tmp_path: Path, script: Path, **options):
    from coupler.runner import Runner

    return Runner(script, tmp_path / "out", quiet=True, **options).execute()


def assert_promise(capsys, status: int, expected_status: int, file_name: str | None, line: int | None,
                   fragment: str, out: Path | None) -> str:
    captured = capsys.readouterr()
    assert status == expected_status, captured.err
    assert "Traceback" not in captured.err + captured.out
    lines = [text for text in captured.err.splitlines() if text.strip()]
    assert len(lines) == 1, captured.err
    if file_name is not None:
        match = LINE.match(lines[0])
        assert match and Path(match["file"]).name == file_name, lines[0]
        assert int(match["line"]) == line, lines[0]
        message = match["message"]
    else:
        message = lines[0]
    assert fragment in message, lines[0]
    if out is not None:
        summary = json.loads((out / "summary.json").read_text())
        assert summary["exit"] != "ok" and message in summary["exit"]
    return message


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_script_line(tmp_path, capsys, case):
    bad, before, after, fragment = CASES[case]
    script, line = build(tmp_path, bad, before, after)
    status = run(tmp_path, script)
    assert_promise(capsys, status, 2, "in.test", line, fragment, tmp_path / "out")


def test_non_utf8_byte_names_its_line(tmp_path, capsys):
    script, line = build(tmp_path, "print hello", [], [])
    data = script.read_bytes().replace(b"print hello", b"print h\xe9llo")
    script.write_bytes(data)
    assert_promise(capsys, run(tmp_path, script), 2, "in.test", line, "UTF-8", tmp_path / "out")


def test_empty_box_before_a_sinter_fix_is_not_bad_input(tmp_path, capsys):
    """A sinter fix on an empty box (atoms come later: fix pour, create_atoms) runs (issue 18;
    tests/test_lammps_habits.py pours into one)."""
    lines = [line for line in granular_lines(n=30) if not line.startswith(("create_atoms", "set ", "velocity"))]
    lines += [THERMAL, "run 10"]
    script = tmp_path / "in.test"
    script.write_text("\n".join(lines) + "\n")
    assert run(tmp_path, script) == 0, capsys.readouterr().err


# ---- coupler state files: garbage, truncated, other versions, mixed pairs -------------------
def checkpointed(tmp_path: Path, capsys, steps: int = 5) -> Path:
    """A coupled run that writes the pair ck.restart + ck.restart.sinter; returns its folder."""
    script, _ = build(tmp_path, THERMAL, [], [f"run {steps}", "write_restart ck.restart"])
    assert run(tmp_path, script) == 0, capsys.readouterr().err
    capsys.readouterr()
    return tmp_path / "out"


def resume_script(tmp_path: Path, restart: Path) -> tuple[Path, int]:
    lines = ["units si", "atom_style sphere", f"read_restart {restart}", "comm_modify vel yes",
             "pair_style granular", f"pair_coeff * * {MODEL}", "fix integrate all nve/sphere",
             "timestep 2e-4", THERMAL, "run 5"]
    script = tmp_path / "in.resume"
    script.write_text("\n".join(lines) + "\n")
    return script, 3


def damage_truncate(state: Path, restart: Path) -> None:
    state.write_bytes(state.read_bytes()[: state.stat().st_size // 2])


def damage_garbage(state: Path, restart: Path) -> None:
    state.write_bytes(b"\x80\x03cos\nsystem\nq\x00X\x02\x00\x00\x00idq\x01\x85q\x02Rq\x03.")   # a pickle


def damage_version(state: Path, restart: Path) -> None:
    with np.load(state) as archive:
        arrays = {k: archive[k] for k in archive.files}
    meta = json.loads(arrays["__meta__"].tobytes())
    meta["version"] = 99
    arrays["__meta__"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    with open(state, "wb") as handle:
        np.savez(handle, **arrays)


def damage_mixed_pair(state: Path, restart: Path) -> None:
    restart.write_bytes(restart.read_bytes()[:-8] + b"\x00" * 8)


def damage_empty(state: Path, restart: Path) -> None:
    state.write_bytes(b"")


def damage_json_not_object(state: Path, restart: Path) -> None:
    with open(state, "wb") as handle:
        np.savez(handle, __meta__=np.frombuffer(b"[1, 2, 3]", dtype=np.uint8))


DAMAGE = {"truncated": (damage_truncate, "truncated or corrupt"), "pickle-garbage": (damage_garbage, "truncated"),
          "other-version": (damage_version, "version 99"), "mixed-pair": (damage_mixed_pair, "not one checkpoint"),
          "empty": (damage_empty, "not a coupler state"), "json-not-object": (damage_json_not_object, "stamp")}


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_damaged_checkpoint_is_refused(tmp_path, capsys, damage):
    folder = checkpointed(tmp_path / "first", capsys)
    restart, state = folder / "ck.restart", folder / "ck.restart.sinter"
    action, fragment = DAMAGE[damage]
    action(state, restart)
    script, line = resume_script(tmp_path, restart)
    assert_promise(capsys, run(tmp_path, script), 2, "in.resume", line, fragment, tmp_path / "out")
    assert not list(folder.glob("*.tmp"))


def test_pair_killed_between_its_renames_is_completed(tmp_path, capsys):
    """A kill between the two renames leaves the new restart beside the old state and the new
    state complete under its temporary name: reading finishes that commit and resumes."""
    older = checkpointed(tmp_path / "older", capsys, steps=3)
    folder = checkpointed(tmp_path / "first", capsys)
    state = folder / "ck.restart.sinter"
    state.rename(folder / "ck.restart.sinter.tmp")
    shutil.copy(older / "ck.restart.sinter", state)            # another generation
    (older / "ck.restart.sinter").rename(older / "unused")
    script, _ = resume_script(tmp_path, folder / "ck.restart")
    assert run(tmp_path, script) == 0, capsys.readouterr().err
    assert not list(folder.glob("*.tmp"))
    # the older state alone is refused: the check is real
    shutil.copy(older / "unused", state)
    assert run(tmp_path / "again", script) == 2
    assert "not one checkpoint" in capsys.readouterr().err


# ---- options ----------------------------------------------------------------------------------
def test_out_is_a_file(tmp_path, capsys):
    script, _ = build(tmp_path, "print hello", [], [])
    (tmp_path / "out").write_text("not a folder")
    assert_promise(capsys, run(tmp_path, script), 2, None, None, "is not a folder", None)


def test_out_lies_under_a_file(tmp_path, capsys):
    from coupler.runner import Runner

    script, _ = build(tmp_path, "print hello", [], [])
    (tmp_path / "file").write_text("x")
    status = Runner(script, tmp_path / "file" / "out", quiet=True).execute()
    assert_promise(capsys, status, 2, None, None, "lies under a file", None)


def test_checkpoint_option_zero(tmp_path, capsys):
    script, _ = build(tmp_path, THERMAL, [], [])
    assert_promise(capsys, run(tmp_path, script, checkpoint_every=0.0), 2, None, None, "--checkpoint", tmp_path / "out")


def test_checkpoint_option_on_plain_script(tmp_path, capsys):
    script, _ = build(tmp_path, "print hello", [], [])
    assert_promise(capsys, run(tmp_path, script, checkpoint_every=1.0), 2, None, None, "coupled script",
                   tmp_path / "out")


def test_resume_without_checkpoint(tmp_path, capsys):
    script, _ = build(tmp_path, THERMAL, [], [])
    (tmp_path / "out").mkdir()
    assert_promise(capsys, run(tmp_path, script, resume=True), 2, None, None, "no checkpoint", tmp_path / "out")


def test_folder_with_checkpoint_needs_resume_or_force(tmp_path, capsys):
    script, _ = build(tmp_path, THERMAL, [], [])
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "ck.restart.sinter").write_text("x")
    assert_promise(capsys, run(tmp_path, script), 2, None, None, "--resume continues it", None)
    assert (tmp_path / "out" / "ck.restart.sinter").exists()     # nothing of the earlier run touched


def test_folder_of_other_files_needs_force(tmp_path, capsys):
    script, _ = build(tmp_path, "print hello", [], [])
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "notes.txt").write_text("mine")
    assert_promise(capsys, run(tmp_path, script), 2, None, None, "not a run folder", None)
    assert (tmp_path / "out" / "notes.txt").read_text() == "mine"


def test_finished_run_folder_starts_clean(tmp_path, capsys):
    script, _ = build(tmp_path, THERMAL, [], ["run 5", "write_restart last_good.restart"])
    assert run(tmp_path, script) == 0
    (tmp_path / "out" / "stale.txt").write_text("from the earlier run")
    (tmp_path / "out" / "last_good.restart.sinter").unlink()
    capsys.readouterr()
    script, _ = build(tmp_path, "print again", [], [])
    assert run(tmp_path, script) == 0
    assert not (tmp_path / "out" / "stale.txt").exists() and not (tmp_path / "out" / "last_good.restart").exists()
    assert "cleared" in json.loads((tmp_path / "out" / "summary.json").read_text())["run_folder"]


# ---- accepted silently before: now said --------------------------------------------------------
def test_restart_without_coupler_state_warns(tmp_path, capsys):
    plain = tmp_path / "in.plain"
    plain.write_text("\n".join(granular_lines(n=30) + ["run 5", "write_restart plain.restart"]) + "\n")
    assert run(tmp_path / "a", plain) == 0
    capsys.readouterr()
    script, _ = resume_script(tmp_path, tmp_path / "a" / "out" / "plain.restart")
    assert run(tmp_path, script) == 0
    assert "has no coupler state" in capsys.readouterr().err


def test_huge_dt_max_still_runs_the_steps(tmp_path, capsys):
    script, _ = build(tmp_path, "sinter/stagger dt_max 1e7", [THERMAL], [])
    assert run(tmp_path, script) == 0, capsys.readouterr().err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["lammps_steps"] == 10 and summary["coupling_steps"] >= 1


def test_kirchhoff_supply_without_a_path_is_said(tmp_path, capsys):
    """A lattice bed on the bottom electrode, the top one 5 cm above it: the supply cannot drive
    its current; the run goes on (the circuit may close later) and says so once."""
    from conftest import INPUTS

    text = (INPUTS / "in.coupled_smoke").read_text()
    text = text.replace("zplane NULL 0.297 contacts", "zplane NULL 0.4 contacts").replace(
        "model zohdi electrode bottom 1.0e4 electrode top 0.0 sigma 1.0e6 absorption 0.5",
        "model kirchhoff anode bottom cathode top current 2 sigma 1.0e6")
    script = tmp_path / "in.open"
    script.write_text(text)
    assert run(tmp_path, script) == 0, capsys.readouterr().err
    err = capsys.readouterr().err
    assert err.count("no conducting path from anode bottom to cathode top") == 1, err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["resistance"] is None        # infinite: JSON null, and said


def test_script_inside_its_run_folder_stays(tmp_path, capsys):
    """A wrapper script written into the run folder (as sinter study does), run twice: the
    second run clears the first's outputs but keeps the script."""
    from coupler.runner import Runner

    out = tmp_path / "out"
    out.mkdir()
    script = out / "in.wrapper"
    script.write_text("\n".join(granular_lines(n=30) + ["run 5"]) + "\n")
    for _ in range(2):
        assert Runner(script, out, quiet=True).execute() == 0, capsys.readouterr().err
    assert script.exists() and (out / "summary.json").exists()


# ---- unit styles without a meaning for the sinter keywords (coupler/units.py) ---------------
@pytest.mark.parametrize("style", ["lj", "real", "metal", "electron"])
def test_atomistic_or_reduced_units_are_refused_at_the_units_line(tmp_path, capsys, style):
    script, _ = build(tmp_path, THERMAL, [], [])
    text = script.read_text()
    assert text.startswith("units si\n")
    script.write_text(text.replace("units si\n", f"units {style}\n", 1))
    assert_promise(capsys, run(tmp_path, script), 2, "in.test", 1, f"units {style}: not supported",
                   tmp_path / "out")


def test_no_units_line_is_lammps_default_lj_refused_at_the_sinter_fix(tmp_path, capsys):
    script, line = build(tmp_path, THERMAL, [], [])
    script.write_text(script.read_text().replace("units si\n", "", 1))
    assert_promise(capsys, run(tmp_path, script), 2, "in.test", line - 1, "unit style here is lj",
                   tmp_path / "out")


def test_units_lj_without_sinter_lines_stays_plain_lammps(tmp_path, capsys):
    script = tmp_path / "in.test"
    script.write_text("units lj\natom_style sphere\nregion b block 0 1 0 1 0 1\ncreate_box 1 b\nrun 0\n")
    assert run(tmp_path, script) == 0, capsys.readouterr().err


# ---- sinter post: which dumps ---------------------------------------------------------------
def _tiny_dump(path: Path) -> None:
    path.write_text("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS ff ff ff\n0 1\n0 1\n0 1\n"
                    "ITEM: ATOMS id radius x y z\n1 0.1 0.5 0.5 0.5\n")


def test_post_refuses_several_dumps_unnamed(tmp_path, capsys):
    from coupler import post

    _tiny_dump(tmp_path / "dump.one.lammpstrj")
    _tiny_dump(tmp_path / "dump.two.lammpstrj")
    assert post.cli([str(tmp_path), "--quiet"]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "2 dumps" in lines[0] and "dump.one" in lines[0] and "dump.two" in lines[0]
    assert "Traceback" not in captured.err + captured.out
    assert not (tmp_path / "post").exists()   # nothing half-written


def test_post_dump_option_names_a_missing_file(tmp_path, capsys):
    from coupler import post

    _tiny_dump(tmp_path / "dump.one.lammpstrj")
    assert post.cli([str(tmp_path), "--dump", "nosuch.lammpstrj", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--dump nosuch.lammpstrj: no such file" in err[0]


# ---- the lmp command line of sinter run --------------------------------------------------------
@pytest.mark.parametrize("argv, fragment", [
    (["-echo", "loud"], "-echo loud: must be one of"),
    (["-in"], "-in: needs a value"),
    (["-log"], "-log: needs a value"),
    (["in.a", "-in", "in.b"], "give the input script once"),
    ([], "give the input script once"),
])
def test_lmp_switch_errors(tmp_path, capsys, argv, fragment, monkeypatch):
    from coupler.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["run", *argv]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0] and "Traceback" not in captured.err
    assert not list(tmp_path.iterdir())   # nothing written
