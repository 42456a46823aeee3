"""A LAMMPS user's habits in a coupled run (issue 18): LAMMPS's own thermo output, the sinter
fixes' global outputs (f_ID[n]), LAMMPS's time-dependent fixes on accepted states only, and
particle insertion (docs/lammps_users.md).

The references are LAMMPS itself: the wheel's ``lmp`` on the mechanics-only version of the same
script (the sinter lines removed), which a coupled run whose fields do not feed the mechanics must
reproduce step for step, and, where the fields do feed the mechanics (softening), the accepted
states' own dumps.
"""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

from conftest import REPO, granular_lines, run_lmp, run_sinter
from coupler.coupling_csv import read_coupling_rows

# observers of the trajectory: every time-dependent fix issue 18 names, and compute msd
OBSERVERS = [
    "compute ke all ke",
    "compute msd all msd",
    "compute slabs all chunk/atom bin/1d z lower 0.25 units box",
    "fix avt all ave/time 2 5 10 c_ke c_msd[4] file avt.txt",
    "fix avc all ave/chunk 5 2 10 slabs vz density/mass file avc.txt",
    "fix ava all ave/atom 1 5 10 vz",
    "compute ava_sum all reduce sum f_ava",
    "fix avr all ave/time 10 1 10 c_ava_sum file avr.txt",
    "fix avh all ave/histo 1 5 10 -2.0 2.0 20 vz mode vector file avh.txt",
    "fix vec all vector 5 c_ke",
    'fix pr all print 10 "$(step) $(c_ke:%.12g) $(f_vec[1]:%.12g) $(c_msd[4]:%.12g)" file print.txt screen no',
    "dump d all custom 10 atoms.dump id x y z vz",
    "dump_modify d sort id format float %.12g",
    "thermo_style custom step atoms c_ke c_msd[4] f_avt[1]",
    "thermo 10",
]
# after the run: fix vector's whole history (9 entries: steps 0, 5, ..., 40)
AFTER = ['print "$(f_vec[1]:%.12g) $(f_vec[2]:%.12g) $(f_vec[5]:%.12g) $(f_vec[9]:%.12g)" file vector.txt']
# two coupled versions of the scene, windows of 5 steps of 2e-4 s: a temperature field that does
# not act on the mechanics (every window's first pass is accepted), and tests/replayfix's fix,
# whose stagger rolls every window back and re-runs LAMMPS in every iteration (as softening does)
SCENES = {
    "thermal": ["fix heat all sinter/thermal temperature 300 capacity 800 conductivity 20",
                "sinter/stagger dt 1e-3 dt_max 1e-3"],
    "rerun": ["fix again all sinter/rerun contraction 0.1",
              "sinter/stagger tol_rerun 1e-3 iterations 8 dt 1e-3 dt_max 1e-3 growth 1"],
}
REPLAYFIX = REPO / "tests" / "replayfix"


def _numbers(path):
    """The numeric rows of a LAMMPS output file (comment lines dropped)."""
    rows = [line.split() for line in path.read_text().splitlines() if line.strip() and not line.startswith("#")]
    return [[float(w) for w in row] for row in rows if all(_is_number(w) for w in row)]


def _is_number(word):
    try:
        float(word)
    except ValueError:
        return False
    return True


def _thermo_rows(log):
    """(header, rows) of every thermo block of a log.lammps."""
    blocks, header = [], None
    for line in log.read_text().splitlines():
        words = line.split()
        if words[:1] == ["Step"]:
            header = words
            blocks.append((header, []))
        elif header and words and all(_is_number(w) for w in words) and len(words) == len(header):
            blocks[-1][1].append([float(w) for w in words])
        elif line.startswith("Loop time"):
            header = None
    return blocks


@pytest.fixture(scope="module")
def plain(tmp_path_factory):
    """The falling bed with the observers, 40 steps under the wheel's lmp."""
    root = tmp_path_factory.mktemp("plain")
    (root / "in.plain").write_text("\n".join(granular_lines(n=120) + OBSERVERS + ["run 40"] + AFTER) + "\n")
    result = run_lmp(root / "in.plain", cwd=root)
    assert result.returncode == 0, result.stdout[-2000:]
    return root


@pytest.fixture(scope="module", params=sorted(SCENES))
def observed(request, tmp_path_factory, plain):
    """(coupled run folder, lmp's folder) of the same scene."""
    root = tmp_path_factory.mktemp(request.param)
    lines = granular_lines(n=120) + OBSERVERS + SCENES[request.param] + ["run 40"] + AFTER
    (root / "in.coupled").write_text("\n".join(lines) + "\n")
    saved = os.environ.get("SINTER_FIX_PATH")
    os.environ["SINTER_FIX_PATH"] = str(REPLAYFIX)
    try:
        result = run_sinter(root / "in.coupled", "--out", root / "coupled", cwd=root)
    finally:
        os.environ.pop("SINTER_FIX_PATH") if saved is None else os.environ.update(SINTER_FIX_PATH=saved)
    assert result.returncode == 0, result.stderr
    summary = json.loads((root / "coupled" / "summary.json").read_text())
    if request.param == "rerun":   # the passes were repeated: rolled back, replayed
        assert summary["iterations"] >= 3 * summary["coupling_steps"] and summary["coupling_steps"] == 8
        assert summary["replayed_windows"] == summary["coupling_steps"]
        assert summary["replay_max_deviation"] == 0.0   # the replay ends where the accepted pass ended
    else:
        assert "replayed_windows" not in summary   # no rollback possible: no extra pass
    return root / "coupled", plain


@pytest.mark.parametrize("name", ["avt.txt", "avc.txt", "avh.txt", "avr.txt", "print.txt", "vector.txt"])
def test_time_dependent_fixes_see_what_lmp_sees(observed, name):
    """fix ave/time (of compute msd too), ave/chunk, ave/histo, ave/atom (through compute reduce),
    print and vector: the same rows at the same steps as lmp. The mechanics is the same arithmetic as lmp's (the replayed windows start
    from an exact restore), so the values agree to their printed digits; 1e-9 allows the last
    digit of a sum taken in another order."""
    rows_c, rows_p = (_numbers(folder / name) for folder in observed)
    assert [len(r) for r in rows_c] == [len(r) for r in rows_p] and len(rows_p) >= (1 if name == "vector.txt" else 4)
    coupled, plain = (np.concatenate([np.array(r) for r in rows]) for rows in (rows_c, rows_p))
    np.testing.assert_allclose(coupled, plain, rtol=1e-9, atol=1e-12)


def test_dumped_trajectory_as_lmp(observed):
    """The dumps of the accepted states are lmp's, per atom id, at every dump step."""
    coupled, plain = observed
    a, b = ((folder / "atoms.dump").read_text().split("ITEM: TIMESTEP") for folder in (coupled, plain))
    assert len(a) == len(b) == 6   # steps 0, 10, ..., 40
    for frame_a, frame_b in zip(a[1:], b[1:]):
        rows_a = np.loadtxt(frame_a.split("ITEM: ATOMS")[1].splitlines()[1:])
        rows_b = np.loadtxt(frame_b.split("ITEM: ATOMS")[1].splitlines()[1:])
        assert frame_a.split()[0] == frame_b.split()[0]
        np.testing.assert_allclose(rows_a, rows_b, rtol=1e-9, atol=1e-12)


def test_thermo_as_lmp_prints_it(observed):
    """log.lammps holds the script's thermo_style at the same steps as under lmp, in one block
    (no stagger pass in it), with the same values, f_ID of a LAMMPS fix included."""
    coupled, plain = (_thermo_rows(folder / "log.lammps") for folder in observed)
    assert len(coupled) == len(plain) == 1
    (head_c, rows_c), (head_p, rows_p) = coupled[0], plain[0]
    assert head_c == head_p
    np.testing.assert_allclose(np.array(rows_c), np.array(rows_p), rtol=1e-9, atol=1e-12)
    assert [r[0] for r in rows_c] == [0, 10, 20, 30, 40]
    assert not (observed[0] / "log.windows.lammps").exists()   # opt-in only (--log-windows)


def test_thermo_line_is_lammps_format(observed):
    """The coupled run's header and lines are LAMMPS's characters, not only its numbers."""
    def block(folder):
        lines = (folder / "log.lammps").read_text().splitlines()
        start = next(k for k, line in enumerate(lines) if line.split()[:1] == ["Step"])
        return lines[start:start + 6]
    coupled, plain = (block(folder) for folder in observed)
    assert coupled[0] == plain[0]
    assert coupled[1] == plain[1]   # step 0: the same state bit for bit


# ---- item 2: the sinter fixes' global outputs --------------------------------------------------
GLOBALS_SCENE = """
thermo_style    custom step time f_current[1] f_current[2] f_current[3] f_current[4] f_heat[1] f_stagger[1] f_stagger[6]
variable        P equal f_current[4]
compute         joule all property/atom d_joule
compute         joule_sum all reduce sum c_joule
fix             volts all print 5 "$(step) $(v_P:%.15g) $(c_joule_sum:%.15g) $(f_current[2]:%.15g) $(f_current[3]:%.15g) $(f_heat[1]:%.15g) $(f_stagger[1])" file volts.txt screen no
fix             heat_in all ave/time 1 5 5 f_heat[4] file heat_in.txt
run             10
"""


@pytest.fixture(scope="module")
def kirchhoff(tmp_path_factory):
    """The coupled smoke bed (tests/inputs/in.coupled_smoke) driven galvanostatically (2 A,
    model kirchhoff) with its sinter fixes' outputs in thermo, a variable, fix print, fix ave/time."""
    root = tmp_path_factory.mktemp("globals")
    text = (REPO / "tests" / "inputs" / "in.coupled_smoke").read_text()
    text = "\n".join(("fix current all sinter/electric model kirchhoff anode bottom cathode top current 2.0 sigma 1.0e6"
                      " rtol 1e-12"   # Ohm and Joule are checked to 1e-9 (not auto's 5e-8)
                      if line.startswith("fix             current") else line)
                     for line in text.splitlines() if not line.startswith("run"))
    (root / "in.kirchhoff").write_text(text + GLOBALS_SCENE)
    result = run_sinter(root / "in.kirchhoff", "--out", root / "out", cwd=root)
    assert result.returncode == 0, result.stderr
    return root / "out"


def test_global_outputs_obey_ohm_and_joule(kirchhoff):
    """f_current: the supply's 2 A; V = I R (f_current[2] = 2 f_current[3]); the network's Joule
    power (f_current[4]) is I^2 R (Tellegen: every contact's I^2/g summed, absorption 1) and the
    sum of the per-atom d_joule (compute reduce). 1e-9: far above the CG's rtol (1e-12 here)."""
    rows = np.array(_numbers(kirchhoff / "volts.txt"))
    assert [r[0] for r in rows] == [0, 5, 10]
    step, power, joule_sum, voltage, resistance, theta_mean, iterations = rows.T
    assert np.all(resistance > 0)
    np.testing.assert_allclose(voltage, 2.0 * resistance, rtol=1e-12)
    np.testing.assert_allclose(power, 4.0 * resistance, rtol=1e-9)
    np.testing.assert_allclose(joule_sum, power, rtol=1e-12)
    assert np.all(iterations[1:] == 1)


def test_global_outputs_match_coupling_csv(kirchhoff):
    """f_heat[1] (mean temperature), f_stagger[1] (iterations) and f_stagger[6] (contacts) in
    LAMMPS's thermo are the
    values coupling.csv holds for the same accepted state; the heat delivered (f_heat[4]) grows
    by the Joule power over each window (trapezoidal rule, eq 36). The header says model
    kirchhoff's mean current is a current (A), not zohdi's density."""
    header_cells = (kirchhoff / "coupling.csv").read_text().splitlines()[0].split(",")
    assert {"time [s]", "current_mean [A]", "theta_mean [K]", "iterations"} <= set(header_cells)
    csv_rows = {int(r["step"]): r for r in read_coupling_rows(kirchhoff / "coupling.csv")}
    (header, rows), = _thermo_rows(kirchhoff / "log.lammps")
    col = {name: k for k, name in enumerate(header)}
    for row in rows[1:]:
        ref = csv_rows[int(row[col["Step"]])]
        assert row[col["f_heat[1]"]] == pytest.approx(float(ref["theta_mean"]), rel=1e-7)   # 8 printed digits
        assert row[col["f_stagger[1]"]] == float(ref["iterations"])
        assert row[col["f_stagger[6]"]] == float(ref["contacts"]) > 0
    heat_in = np.array(_numbers(kirchhoff / "heat_in.txt"))
    power = np.array(_numbers(kirchhoff / "volts.txt"))[:, 1]
    assert heat_in[-1, 1] > heat_in[0, 1] > 0
    # heat over 5 windows of 1e-4 s at ~constant power: P * 5e-4 s (the power drifts by 1e-4)
    assert heat_in[-1, 1] - heat_in[0, 1] == pytest.approx(power[1] * 5e-4, rel=1e-3)


def test_out_of_range_global_is_refused_at_its_line(tmp_path):
    """f_heat[7] of a 6-entry vector: refused at the line naming it, with the entries listed."""
    text = (REPO / "tests" / "inputs" / "in.coupled_smoke").read_text().replace(
        "run             20", "variable bad equal f_heat[7]\nrun 20")
    (tmp_path / "in.bad").write_text(text)
    result = run_sinter(tmp_path / "in.bad", "--out", tmp_path / "out", cwd=tmp_path)
    assert result.returncode == 2
    line = next(k for k, t in enumerate(text.splitlines(), start=1) if t.startswith("variable bad"))
    assert result.stderr.strip().splitlines()[-1].startswith(f"in.bad:{line}: f_heat[7]: fix heat has 6 global values: [1] theta_mean (K)")


# ---- item 4: insertion ------------------------------------------------------------------------
POUR = """units           si
atom_style      sphere
boundary        f f f
comm_modify     vel yes
region          box block 0 1 0 1 0 2 units box
create_box      1 box
{sinter}
variable        law string "hertz/material 1e6 0.3 0.3 damping coeff_restitution tangential linear_nohistory 1.0 0.5"
pair_style      granular
pair_coeff      * * ${{law}}
fix             walls all wall/gran granular ${{law}} zplane 0 2
fix             sx all wall/gran granular ${{law}} xplane 0 1
fix             sy all wall/gran granular ${{law}} yplane 0 1
fix             g all gravity 9.81 vector 0 0 -1
fix             nve all nve/sphere
region          slab block 0.1 0.9 0.1 0.9 0.2 0.8 units box
fix             ins all pour 40 1 4242 region slab diam one 0.1 dens 2000 2000
neighbor        0.01 bin
neigh_modify    delay 0 every 1 check yes
timestep        0.000244140625
thermo_style    custom step atoms
thermo          50
dump            d all custom 50 pour.dump id x y z vz {fields}
dump_modify     d sort id format float %.12g
run             400
create_atoms    1 single 0.5 0.5 1.5 units box
set             atom 41 diameter 0.1 density 2000
run             50
"""
POURED = {"thermal": "fix heat all sinter/thermal temperature 300 capacity 800 conductivity 20",
          "rerun": "fix heat all sinter/thermal temperature 300 capacity 800 conductivity 20\n"
                   "fix again all sinter/rerun contraction 0.1\nsinter/stagger tol_rerun 1e-3 iterations 8"}


def _frames(path):
    """{step: rows sorted by id} of a dump."""
    frames = {}
    for chunk in path.read_text().split("ITEM: TIMESTEP")[1:]:
        lines = chunk.strip().splitlines()
        start = next(k for k, line in enumerate(lines) if line.startswith("ITEM: ATOMS"))
        rows = lines[start + 1:]
        rows = rows[:next((k for k, line in enumerate(rows) if line.startswith("ITEM:")), len(rows))]
        frames[int(lines[0])] = np.loadtxt(rows, ndmin=2) if rows else np.zeros((0, 0))
    return frames


@pytest.fixture(scope="module")
def poured_plain(tmp_path_factory):
    root = tmp_path_factory.mktemp("pour_plain")
    (root / "in.pour").write_text(POUR.format(sinter="", fields=""))
    result = run_lmp(root / "in.pour", cwd=root)
    assert result.returncode == 0, result.stdout[-2000:]
    return _frames(root / "pour.dump")


@pytest.mark.parametrize("scene", sorted(POURED))
def test_pour_into_an_empty_box_with_sinter_fixes(tmp_path, poured_plain, scene):
    """Sinter fixes declared on an empty box, then fix pour and a coupled run, then create_atoms
    and another: the trajectory (inserted atoms included) is lmp's, per atom id, at every dump
    step, and every new atom starts at the fix's T0 = 300 K (both when the fields act on nothing,
    and when the stagger repeats its passes: fix pour then inserts on the replays only)."""
    (tmp_path / "in.pour").write_text(POUR.format(sinter=POURED[scene], fields="d_temperature"))
    saved = os.environ.get("SINTER_FIX_PATH")
    os.environ["SINTER_FIX_PATH"] = str(REPLAYFIX)
    try:
        result = run_sinter(tmp_path / "in.pour", "--out", tmp_path / "out", cwd=tmp_path)
    finally:
        os.environ.pop("SINTER_FIX_PATH") if saved is None else os.environ.update(SINTER_FIX_PATH=saved)
    assert result.returncode == 0, result.stderr
    coupled = _frames(tmp_path / "out" / "pour.dump")
    assert sorted(coupled) == sorted(poured_plain) and len(coupled) >= 9
    assert len(coupled[450]) == 41 and 0 < len(coupled[50]) <= 40
    for step, rows in coupled.items():
        if rows.size == 0:   # before the first insertion
            assert poured_plain[step].size == 0
            continue
        np.testing.assert_allclose(rows[:, :5], poured_plain[step], rtol=1e-9, atol=1e-12)
        assert np.all(rows[:, 5] == 300.0)


# fix deposit has no diameter keyword: its atoms are LAMMPS's default spheres (diameter 1,
# density 1), so the box is 10x larger than the pour's; 30 atoms, one every 10 steps, shot at the
# floor (vz -3..-1 m/s) so that they bounce and touch before the dumps compare them
DEPOSIT = POUR.replace("0 1 0 1 0 2", "0 10 0 10 0 20").replace("zplane 0 2", "zplane 0 20").replace(
    "xplane 0 1", "xplane 0 10").replace("yplane 0 1", "yplane 0 10").replace(
    "slab block 0.1 0.9 0.1 0.9 0.2 0.8", "slab block 1 9 1 9 1 3").replace(
    "pour 40 1 4242 region slab diam one 0.1 dens 2000 2000",
    "deposit 30 1 10 4242 region slab near 1.0 vz -3 -1 attempt 50 units box").replace(
    "neighbor        0.01", "neighbor        0.2").replace("timestep        0.000244140625",
                                                         "timestep        0.00048828125").replace(
    "create_atoms    1 single 0.5 0.5 1.5 units box\nset             atom 41 diameter 0.1 density 2000",
    "create_atoms    1 single 5 5 8 units box").replace("pour.dump", "deposit.dump")


@pytest.fixture(scope="module")
def deposited_plain(tmp_path_factory):
    root = tmp_path_factory.mktemp("deposit_plain")
    (root / "in.deposit").write_text(DEPOSIT.format(sinter="", fields=""))
    result = run_lmp(root / "in.deposit", cwd=root)
    assert result.returncode == 0, result.stdout[-2000:]
    return _frames(root / "deposit.dump")


@pytest.mark.parametrize("scene", sorted(POURED))
def test_deposit_into_an_empty_box_with_sinter_fixes(tmp_path, deposited_plain, scene):
    """As the pour test, with fix deposit (a pre_exchange inserter with its own random sequence
    and overlap test, ``near``): sinter fixes on an empty box, 30 deposited atoms and one created
    between runs follow lmp's trajectory per atom id at every dump step, with and without repeated
    passes (deposit then inserts on the replays only), and every new atom starts at T0 = 300 K."""
    (tmp_path / "in.deposit").write_text(DEPOSIT.format(sinter=POURED[scene], fields="d_temperature"))
    saved = os.environ.get("SINTER_FIX_PATH")
    os.environ["SINTER_FIX_PATH"] = str(REPLAYFIX)
    try:
        result = run_sinter(tmp_path / "in.deposit", "--out", tmp_path / "out", cwd=tmp_path)
    finally:
        os.environ.pop("SINTER_FIX_PATH") if saved is None else os.environ.update(SINTER_FIX_PATH=saved)
    assert result.returncode == 0, result.stderr
    if scene == "rerun":   # the passes were repeated and replayed: deposit saw the replays only
        summary = json.loads((tmp_path / "out" / "summary.json").read_text())
        assert summary["replayed_windows"] == summary["coupling_steps"] > 0
    coupled = _frames(tmp_path / "out" / "deposit.dump")
    assert sorted(coupled) == sorted(deposited_plain) and len(coupled) >= 9
    assert len(coupled[450]) == 31 and len(coupled[50]) == 5 and len(coupled[400]) == 30
    for step, rows in coupled.items():
        if rows.size == 0:   # before the first insertion
            assert deposited_plain[step].size == 0
            continue
        np.testing.assert_allclose(rows[:, :5], deposited_plain[step], rtol=1e-9, atol=1e-12)
        assert np.all(rows[:, 5] == 300.0)

# insertion across a restart: fix pour is not restartable in LAMMPS (defined again after
# read_restart it starts pouring anew), so atoms are created between runs with create_atoms
INSERT_RESTART = REPO / "tests" / "scenes" / "in.insert_restart"
T_COLUMN = 7   # id x y z vx vy vz temperature


@pytest.fixture(scope="module")
def inserted_straight(tmp_path_factory):
    """The uninterrupted run of tests/scenes/in.insert_restart, checkpointing at t = 0.13 s (mid
    second run: after atom 76 was created, before atom 77 is)."""
    root = tmp_path_factory.mktemp("insert_straight")
    result = run_sinter(INSERT_RESTART, "--out", root / "out", "--quiet", "--checkpoint", "0.13", cwd=root)
    assert result.returncode == 0, result.stderr
    final = np.loadtxt(root / "out" / "final.dump", skiprows=9)
    assert final.shape == (77, 8) and final[:, 0].tolist() == list(range(1, 78))
    assert final[75, T_COLUMN] > 300.0   # atom 76 reached the heated bed: a field value to carry over
    assert final[76, T_COLUMN] == 300.0   # atom 77 touches nothing: it keeps its T0
    return root / "out", final


def test_atoms_created_before_write_restart_continue_after_read_restart(tmp_path, inserted_straight):
    """create_atoms between coupled runs, then write_restart; a second script starts with
    read_restart (the same scene, -var mode resume), creates another atom and continues: its final
    state equals the uninterrupted run's bitwise per atom id (the same rank; the restart carries
    the created atom's temperature, 76 is not taken for a new atom), and the atom created after
    the restart gets T0."""
    out, straight = inserted_straight
    for name in ("half.restart", "half.restart.sinter"):
        (tmp_path / name).write_bytes((out / name).read_bytes())
    result = run_sinter(INSERT_RESTART, "--out", tmp_path / "out", "--quiet", "-var", "mode", "resume", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert np.array_equal(np.loadtxt(tmp_path / "out" / "final.dump", skiprows=9), straight)


def test_atoms_created_before_a_checkpoint_continue_after_resume(tmp_path, inserted_straight):
    """The same across ``sinter run --checkpoint 0.13`` / ``--resume``: the checkpoint falls after
    the first create_atoms (which the resume passes on the way) and before the second (which it
    runs): bitwise the uninterrupted run's final state, the new atom at T0."""
    out, straight = inserted_straight
    (tmp_path / "out").mkdir()
    for name in ("checkpoint.restart", "checkpoint.restart.sinter", "coupling.csv"):
        (tmp_path / "out" / name).write_bytes((out / name).read_bytes())
    result = run_sinter(INSERT_RESTART, "--out", tmp_path / "out", "--quiet", "--checkpoint", "0.13", "--resume",
                        cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["resumed_from"]["step"] == 130
    assert np.array_equal(np.loadtxt(tmp_path / "out" / "final.dump", skiprows=9), straight)

def test_global_output_tables_are_the_declarations():
    """docs/lammps_users.md lists every fix's global vector as the fix declares it (name, unit, in
    order) and the stagger's: one place per concern, the docs checked against it."""
    import re

    from coupler.lammps_view import STAGGER_GLOBALS
    from fixes.registry import styles

    text = (REPO / "docs" / "lammps_users.md").read_text()
    for title, fid, entries in ([(f"fix ID group sinter/{s}", "f_ID", c.global_vector)
                                 for s, c in sorted(styles().items()) if c.global_vector]
                                + [("the stagger", "f_stagger", STAGGER_GLOBALS)]):
        section = text[text.index(f"**{title}"):]
        rows = re.findall(rf"^\| `{re.escape(fid)}\[(\d+)\]` \| (\S+) \| (\S+) \|", section, re.M)[:len(entries)]
        assert rows == [(str(k), g.name, g.unit or "-") for k, g in enumerate(entries, start=1)], title


def test_pour_with_repeated_passes_on_two_ranks(tmp_path, poured_plain):
    """The same poured bed on 2 MPI ranks, the stagger repeating its passes: lmp's trajectory per
    atom id, T0 on every new atom (the replays, the gate and new_atoms are collective)."""
    import subprocess
    import sys

    from conftest import MPIRUN, subprocess_env

    (tmp_path / "in.pour").write_text(POUR.format(sinter=POURED["rerun"], fields="d_temperature"))
    env = subprocess_env()
    env["SINTER_FIX_PATH"] = str(REPLAYFIX)
    result = subprocess.run([str(MPIRUN), "-np", "2", sys.executable, "-m", "coupler", "run", "in.pour", "--out",
                             "out", "--quiet"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    coupled = _frames(tmp_path / "out" / "pour.dump")
    assert sorted(coupled) == sorted(poured_plain)
    for step, rows in coupled.items():
        if rows.size:
            np.testing.assert_allclose(rows[:, :5], poured_plain[step], rtol=1e-9, atol=1e-12)
            assert np.all(rows[:, 5] == 300.0)


def test_deposit_on_two_ranks_as_on_one(tmp_path):
    """fix deposit in a coupled run whose fields act on the mechanics (a heated floor, softening;
    tests/scenes/in.deposit_heated), the box cut through the deposit region: 1 and 2 ranks give
    the same final state per atom id (positions, velocities, temperatures, stiffness factors).
    Two defects broke it: pair granular/soften left the radii fix deposit (and pour) will insert
    out of its cutoff, so a run begun on an empty box had no ghost atoms and the deposited atoms
    did not touch across the rank boundary; and an atom LAMMPS creates inside a pass took the
    stiffness factor its slot held (a ghost's on 2 ranks, 0 on 1) until the window's end. The
    floor is an electrode too: the current's cluster search failed on a rank owning no atom,
    and a deposited atom took its slot's stale Joule heat (a ghost's on 2 ranks) into its first
    heat solve. 1e-9: the contacts' sums and the current's CG may run in another order on 2
    ranks (measured: bitwise equal)."""
    import subprocess
    import sys

    from conftest import MPIRUN, subprocess_env

    scene = REPO / "tests" / "scenes" / "in.deposit_heated"
    finals = {}
    for ranks in (1, 2):
        cmd = [sys.executable, "-m", "coupler", "run", str(scene), "--out", f"out{ranks}", "--quiet"]
        if ranks > 1:
            cmd = [str(MPIRUN), "-np", str(ranks)] + cmd
        result = subprocess.run(cmd, cwd=tmp_path, env=subprocess_env(), capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, result.stderr
        finals[ranks] = np.loadtxt(tmp_path / f"out{ranks}" / "final.dump", skiprows=9)
    one, two = finals[1], finals[2]
    assert one.shape == (30, 10) and one[:, 0].tolist() == list(range(1, 31))
    # the scene does what it is for: atoms on both sides of the cut, heated through contacts
    assert (one[:, 1] < 5).sum() >= 5 and (one[:, 1] > 5).sum() >= 5
    assert (one[:, 7] > 300.0).sum() >= 10 and one[:, 8].min() < 0.75 and (one[:, 9] > 0).sum() >= 10
    np.testing.assert_allclose(two, one, rtol=1e-9, atol=1e-12)


# ---- the acceptance scene ---------------------------------------------------------------------
def _mechanics_only(text: str) -> str:
    """The scene without its sinter lines: what lmp runs (the sinter outputs replaced by 0)."""
    out = []
    for line in text.splitlines():
        words = line.split()
        if words[:1] == ["sinter/stagger"] or (len(words) > 3 and words[0] == "fix" and words[3].startswith("sinter/")):
            continue
        if words[:1] == ["variable"] and len(words) > 3 and words[3].startswith("f_"):
            line = f"variable {words[1]} equal 0"
        elif words[:1] in (["thermo_style"], ["dump"]):
            line = " ".join(w for w in words if not w.startswith(("f_", "d_")))
        out.append(line)
    return "\n".join(out) + "\n"


def test_acceptance_scene_has_lmps_output_steps(tmp_path):
    """tests/scenes/in.die_fill, written as a LAMMPS user writes a scene (units micro, fix pour
    into an empty box with the sinter fixes declared, thermo_style custom with f_ references, fix
    ave/time of them, a dump of the fields with dump_modify time yes, write_restart between the
    stages, a moving lid electrode): sinter run gives the thermo blocks, ave/time rows and dump
    frames (with their times) at the steps lmp gives on its mechanics-only version; the fill (no
    field acts on anything yet) is lmp's to the printed digit; the restart pair is written; the
    current (5e12 nA = 5 kA), once the lid closes the circuit, heats the bed."""
    scene = REPO / "tests" / "scenes" / "in.die_fill"
    (tmp_path / "lmp").mkdir()
    (tmp_path / "lmp" / "in.die_fill").write_text(_mechanics_only(scene.read_text()))
    plain = run_lmp(tmp_path / "lmp" / "in.die_fill", cwd=tmp_path / "lmp")
    assert plain.returncode == 0, plain.stdout[-2000:]
    coupled = run_sinter(scene, "--out", tmp_path / "out", cwd=tmp_path)
    assert coupled.returncode == 0, coupled.stderr
    out, ref = tmp_path / "out", tmp_path / "lmp"
    blocks_c, blocks_p = _thermo_rows(out / "log.lammps"), _thermo_rows(ref / "log.lammps")
    assert [[r[0] for r in rows] for _, rows in blocks_c] == [[r[0] for r in rows] for _, rows in blocks_p]
    assert [len(b[1]) for b in blocks_c] == [9, 13]
    (head, rows), (head_p, rows_p) = blocks_c[0], blocks_p[0]
    for name in ("Step", "Time", "Atoms", "c_ke"):   # the fill: lmp's values
        np.testing.assert_allclose([r[head.index(name)] for r in rows], [r[head_p.index(name)] for r in rows_p],
                                   rtol=1e-7)
    history, history_p = np.array(_numbers(out / "history.txt")), np.array(_numbers(ref / "history.txt"))
    assert np.array_equal(history[:, 0], history_p[:, 0])
    fill = history[:, 0] <= 400
    np.testing.assert_allclose(history[fill, 1], history_p[fill, 1], rtol=1e-5)   # %g's 6 digits
    frames, frames_p = _frames(out / "die.lammpstrj"), _frames(ref / "die.lammpstrj")
    assert sorted(frames) == sorted(frames_p) and [len(f) for f in frames.values()] == [len(f) for f in frames_p.values()]
    assert (out / "filled.restart").exists() and (out / "filled.restart.sinter").exists()
    (head, rows) = blocks_c[1]
    assert rows[-1][head.index("f_current[1]")] == 5e12 and rows[-1][head.index("v_theta")] > 300.0
    times = [line for line in (out / "die.lammpstrj").read_text().split("ITEM: TIME\n")[1:]]
    times_p = [line for line in (ref / "die.lammpstrj").read_text().split("ITEM: TIME\n")[1:]]
    assert [t.split()[0] for t in times] == [t.split()[0] for t in times_p] and len(times) == len(frames)


def test_created_atoms_take_the_t0_of_their_type(tmp_path):
    """``temperature 300 500`` (one per type): atoms created between coupled runs start at the T0
    of their type, as those present at the fix's line (in its group: a LAMMPS group is static, so
    an atom created after a `group` command is outside it and starts at 0 K)."""
    lines = [line for line in granular_lines(n=0) if not line.startswith(("create_atoms", "set ", "velocity"))]
    lines = [line.replace("create_box 1 box", "create_box 2 box") for line in lines]
    lines += ["create_atoms 1 single 0.3 0.3 0.5 units box", "create_atoms 2 single 0.7 0.7 0.5 units box",
              "set group all diameter 0.1 density 2000",
              "fix heat all sinter/thermal temperature 300 500 capacity 800 conductivity 20", "run 2",
              "create_atoms 2 single 0.3 0.7 0.5 units box", "create_atoms 1 single 0.7 0.3 0.5 units box",
              "set atom 3*4 diameter 0.1 density 2000", "run 2",
              "write_dump all custom final.dump id type d_temperature modify sort id"]
    (tmp_path / "in.types").write_text("\n".join(lines) + "\n")
    result = run_sinter(tmp_path / "in.types", "--out", tmp_path / "out", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    rows = _frames(tmp_path / "out" / "final.dump")[4]
    assert rows[:, 2].tolist() == [300.0, 500.0, 500.0, 300.0]
