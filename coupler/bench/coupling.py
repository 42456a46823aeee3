"""Benchmark: one coupling iteration (and the field update alone) against one LAMMPS mechanics step.

Scene (written by :func:`write_bed_script`, shared with the memory and mpi_scaling benchmarks): a
compacted powder bed of the paper's spheres (R = 0.075 m, 2000 kg/m^3) on an fcc lattice whose
nearest neighbours overlap by 3% of the diameter (12 contacts per sphere, as near full compaction),
periodic in y and z, between the bottom electrode (x plane) and a platen (a moving plane region),
both touching their layer by 3% of R; gravity along -x, the paper's drag; ``hertz/material``
contacts (LAMMPS's ``pair_style granular``, or the project's ``granular/soften`` when the scene
softens). ``effects``:

- ``none``:   plain LAMMPS (no sinter line), the reference mechanics step;
- ``fields``: current (zohdi, bottom J* = 2e3 and platen 0, so eq 42 has something to solve),
  Joule heat, conduction (platen held at 1000 K, bottom a cooled copper plate at 300 K);
  the mechanics is not fed back, so every window accepts at its first iteration;
- ``all``:    ``fields`` plus softening (plugin pair style and walls, the paper's law) and, when
  fixes/fix_bond.py is present, adhesive bonds: every effect the coupler has; with bonds the ghost
  cutoff follows the shipped scenes' rule, 1.1 x the longest bond 2 R (1 + eps_star) (0.173 m).

The stagger's window is the LAMMPS time step (the paper's n = 1), so a window is one iteration =
one LAMMPS step plus the coupling work. Each size runs twice, as child processes through
``coupler.runner.Runner``: ``none`` (LAMMPS's own "Loop time" per step of a plain ``run``) and
``fields`` (the stagger's per-stage ``timings`` from summary.json and the wall time spent inside
``Stagger.window``, timed in the child). Reported per size:

- (a) issue 11: coupling iteration = (window time - LAMMPS time) / iterations, against one plain
  LAMMPS step; also the stagger's own LAMMPS time per step (``run 1 pre no post no`` per window);
- (b) issue 3: field update per coupling step = (contacts + assembly + electric + thermal) /
  windows, against one plain LAMMPS step at 1e4 particles (goal <= 0.5).

quick: 1e3 particles only (< 30 s). Returns and writes ``out_dir/coupling.json``.
"""
from __future__ import annotations

import json
import math
import os
import pathlib
import subprocess
import sys
import time

from coupler.inputs import CODE_ROOT as REPO  # the clone or the installed package
SIZES_FULL = (1000, 10000, 50000)
SIZES_QUICK = (1000,)
GOAL_FIELD_OVER_STEP = 0.5      # issue 3, at 1e4 particles
GOAL_FIELD_OVER_STEP_16 = 1.0   # issue 16's goal (its moonshot: issue 3's 0.5)
RADIUS = 0.075                  # m, the paper's
OVERLAP = 0.03                  # of the diameter: neighbour spacing 0.97 D
TIMESTEP = 5e-4                 # s: ~1/20 of the Hertz contact time at these overlaps (E = 1e7 Pa)
# steps per size: enough windows to average over, little enough for this shared 2-core machine
STEPS = {1000: 200, 10000: 60, 50000: 15}
BOND_EPS_STAR = 0.05            # the bonds' eps_star (effects all)
# the ghost cutoff of the shipped scenes (lammps_inputs/zohdi2014_effects_full.in): the longest bond,
# 2 R (1 + eps_star), and 10% (fixes/fix_bond.py checks that it covers 2 R_max (1 + rupture))
GHOST_CUTOFF = 1.1 * 2.0 * RADIUS * (1.0 + BOND_EPS_STAR)
MODEL = "hertz/material 1e7 0.3 0.3 damping coeff_restitution tangential linear_nohistory 1.0 0.1 limit_damping"


def lattice_cells(n: int) -> tuple[int, int]:
    """(cells across y and z, cells up x) of an fcc bed with at least n atoms, ~cubic.

    Parameters
    ----------
    n : int

    Returns
    -------
    (int, int)
    """
    side = max(1, round((n / 4.0) ** (1.0 / 3.0)))
    return side, max(1, math.ceil(n / (4.0 * side * side)))


def bed_atoms(n: int) -> int:
    """The atom count of the bed :func:`lattice_cells` gives for ``n`` (4 per fcc cell).

    Parameters
    ----------
    n : int

    Returns
    -------
    int
    """
    side, up = lattice_cells(n)
    return 4 * side * side * up


def write_bed_script(path: pathlib.Path, n: int, effects: str, steps: int, platen_speed: float = 0.0,
                     timestep: float = TIMESTEP, processors: str | None = None,
                     bond_ghost_cutoff: float | None = GHOST_CUTOFF) -> pathlib.Path:
    """The compacted-bed scene (module docstring) with about n atoms (``bed_atoms(n)`` exactly).

    effects: none | fields | all. platen_speed (m/s, down) > 0 makes it a compaction.

    Parameters
    ----------
    path : pathlib.Path
        The script to write.
    n : int
        About this many atoms.
    effects : {"none", "fields", "all"}
    steps : int
        Mechanics steps.
    platen_speed : float
        m/s, downwards.
    timestep : float
        The mechanics step (s).
    processors : str, optional
        A ``processors`` grid (e.g. "2 1 1").
    bond_ghost_cutoff : float or None
        ``comm_modify cutoff`` (m) of a script with bonds (default: the shipped scenes' rule,
        ``GHOST_CUTOFF``, 0.173 m); None: LAMMPS's default (pair cutoff plus skin, 0.165 m,
        already longer than a bond's 2 R (1 + rupture) = 0.1575 m).

    Returns
    -------
    pathlib.Path
    """
    from fixes.registry import styles

    if effects not in ("none", "fields", "all"):
        raise ValueError(f"effects must be none, fields or all, not {effects!r}")
    side, up = lattice_cells(n)
    diameter = 2.0 * RADIUS
    lattice = (1.0 - OVERLAP) * diameter * math.sqrt(2.0)      # fcc cube edge, nn = a / sqrt(2)
    width = side * lattice
    first = 0.25 * lattice                                      # lattice origin 0.25: lowest layer
    top = first + (2 * up - 1) * 0.5 * lattice                  # highest layer
    floor = first - (1.0 - OVERLAP) * RADIUS
    ceiling = top + (1.0 - OVERLAP) * RADIUS
    soften = effects == "all"
    pair, wall = ("granular/soften", "wall/gran/soften") if soften else ("granular", "wall/gran granular")
    region_wall = "wall/gran/soften" if soften else "wall/gran/region granular"
    bond = soften and "bond" in styles()
    lines = [
        f"# compacted fcc bed, {bed_atoms(n)} spheres, effects {effects} (coupler/bench/coupling.py)",
        "units           si",
        "atom_style      sphere",
        "atom_modify     map array",
        "boundary        f p p",
        "comm_modify     vel yes" + (f" cutoff {bond_ghost_cutoff:.6g}" if bond and bond_ghost_cutoff else ""),
    ]
    if processors:
        lines.append(f"processors      {processors}")
    lines += [
        f"region          box block {floor - 0.05} {ceiling + 0.05} 0 {width} 0 {width} units box",
        "create_box      1 box",
        f"lattice         fcc {lattice} origin 0.25 0.25 0.25",
        f"region          bed block 0 {up * lattice} 0 {width} 0 {width} units box",
        "create_atoms    1 region bed",
        f"set             type 1 diameter {diameter}",
        "set             type 1 density 2000",
        "neighbor        0.015 bin",
        "neigh_modify    delay 0 every 1 check yes",
        f"pair_style      {pair}",
        f"pair_coeff      * * {MODEL}",
        f"variable        platen_dx equal -{platen_speed}*time",
        f"region          platen plane {ceiling} 0 0 -1 0 0 side in move v_platen_dx NULL NULL units box",
        f"fix             bottom all {wall} {MODEL} xplane {floor} NULL contacts",
        f"fix             platen all {region_wall} {MODEL} region platen contacts",
        "fix             integrate all nve/sphere",
        "fix             gravity all gravity 9.81 vector -1 0 0",
        f"fix             drag all viscous {0.1 * 6 * math.pi * RADIUS}",
        f"timestep        {timestep}",
    ]
    if effects != "none":
        lines += [
            "fix             current all sinter/electric model zohdi electrode bottom 2e3 electrode platen 0 &",
            "                sigma 0.1 absorption 0.5",
            "fix             heat all sinter/thermal temperature 300 capacity 100 conductivity 100 &",
            "                wall platen fixed 1000 wall bottom conduct 300 400",
        ]
    if soften:
        lines.append("fix             soft all sinter/soften law zohdi theta_star 500 kmin_ratio 0.01")
    if bond:
        lines.append(f"fix             glue all sinter/bond eps_star {BOND_EPS_STAR} K_b 1e5 p 2 soften soft")
    if effects != "none":
        lines.append(f"sinter/stagger  scheme fixed-point tol 5e-4 iterations 10 dt {timestep} dt_max {timestep}")
    # the shipped scenes' kind of thermo line (in.zohdi2014: no energy or pressure keyword), kept
    # for comparison with earlier rounds: LAMMPS's default style (pe, press) made every pass after a
    # restore a full ``run 0 pre yes`` set-up until the checkpoints kept the energy and virial
    # tallies (fixes/plugin/sinter_tallies.cpp, docs/scaling.md sec. 5); both now run alike
    lines += ["thermo_style    custom step time ke atoms", "thermo          1000", f"run             {steps}", ""]
    path.write_text("\n".join(lines))
    return path


# ---- the child process: one run through the Runner, timed ---------------------------------------

def child_main(script: str, out: str) -> None:
    """Run ``script`` with the Runner (rank-aware), time the stagger's windows, print one JSON line
    (rank 0): summary.json plus ``window_seconds`` and ``windows`` (peak memory: coupler/bench/memory.py).

    Parameters
    ----------
    script : str
        The input script.
    out : str
        The run folder.
    """
    from mpi4py import MPI

    from coupler.coupling import loop as loop_module
    from coupler.runner import Runner

    timed = {"window_seconds": 0.0, "windows": 0}
    original = loop_module.WindowLoop.window

    def timed_window(self, *args, **kwargs):
        start = time.perf_counter()
        try:
            return original(self, *args, **kwargs)
        finally:
            timed["window_seconds"] += time.perf_counter() - start
            timed["windows"] += 1

    loop_module.WindowLoop.window = timed_window   # instrumentation only: the same method runs
    status = Runner(pathlib.Path(script), pathlib.Path(out), quiet=True, progress=False).execute()
    comm = MPI.COMM_WORLD
    window_max = comm.allreduce(timed["window_seconds"], op=MPI.MAX)
    if comm.Get_rank() == 0:
        summary = json.loads((pathlib.Path(out) / "summary.json").read_text())
        summary.update(timed, window_seconds=window_max, status=status)
        print("RESULT " + json.dumps(summary), flush=True)


def env() -> dict:
    """The environment of a benchmark child: this checkout first on PYTHONPATH, one OpenMP thread.

    Returns
    -------
    dict
    """
    out = dict(os.environ)
    out["PYTHONPATH"] = str(REPO) + (os.pathsep + out["PYTHONPATH"] if out.get("PYTHONPATH") else "")
    out["OMP_NUM_THREADS"] = "1"
    return out


def run_child(script: pathlib.Path, out: pathlib.Path, ranks: int = 1, module: str = "coupler.bench.coupling",
              timeout: float = 1800) -> dict:
    """Run child_main of ``module`` in a fresh process (``mpirun -np ranks`` when ranks > 1).

    Parameters
    ----------
    script : pathlib.Path
    out : pathlib.Path
        The run folder.
    ranks : int
    module : str
        The module whose child_main runs.
    timeout : float
        Seconds.

    Returns
    -------
    dict
        The child's JSON line plus ``process_seconds`` (s).
    """
    command = [sys.executable, "-c", f"import sys; from {module} import child_main; child_main(sys.argv[1], sys.argv[2])",
               str(script), str(out)]
    if ranks > 1:
        command = [str(pathlib.Path(sys.executable).with_name("mpirun")), "-np", str(ranks)] + command
    start = time.perf_counter()
    done = subprocess.run(command, cwd=None, env=env(), capture_output=True, text=True, timeout=timeout)
    seconds = time.perf_counter() - start
    lines = [line for line in done.stdout.splitlines() if line.startswith("RESULT ")]
    if done.returncode != 0 or not lines:
        raise RuntimeError(f"{script.name} failed ({done.returncode}):\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}")
    result = json.loads(lines[-1][len("RESULT "):])
    result["process_seconds"] = seconds
    if result["status"] != 0:
        raise RuntimeError(f"{script.name}: sinter run ended with {result['exit']}")
    return result


def loop_time_per_step(log: pathlib.Path) -> float:
    """LAMMPS's "Loop time" of the last run in ``log`` over its steps.

    Parameters
    ----------
    log : pathlib.Path
        A log.lammps.

    Returns
    -------
    float
        Seconds per step.
    """
    import re

    found = re.findall(r"^Loop time of (\S+) on \d+ procs for (\d+) steps", log.read_text(), re.M)
    seconds, steps = found[-1]
    return float(seconds) / int(steps)


def last_contacts(csv: pathlib.Path) -> int | None:
    """The contact count of the last accepted window (coupling.csv column ``contacts``).

    Parameters
    ----------
    csv : pathlib.Path
        A coupling.csv.

    Returns
    -------
    int or None
        None without rows or the column.
    """
    from coupler.coupling_csv import read_coupling_rows   # its header carries units: "time [s]"

    rows = read_coupling_rows(csv)
    return int(rows[-1]["contacts"]) if rows and rows[-1].get("contacts") else None


FIELD_STAGES = ("contacts", "assembly", "electric", "thermal")


def measure_size(n: int, work: pathlib.Path) -> dict:
    """One bed size: the plain and the coupled (``fields``) run, and their per-step ratios.

    Parameters
    ----------
    n : int
        About this many atoms.
    work : pathlib.Path
        The folder of the runs.

    Returns
    -------
    dict
        Times (s) and ratios (dimensionless) of this size.
    """
    steps = STEPS.get(n, 50)
    plain_dir, coupled_dir = work / f"plain_{n}", work / f"fields_{n}"
    plain = run_child(write_bed_script(work / f"in.bed_none_{n}", n, "none", steps), plain_dir)
    coupled = run_child(write_bed_script(work / f"in.bed_fields_{n}", n, "fields", steps), coupled_dir)
    lammps_step = loop_time_per_step(plain_dir / "log.lammps")
    t = coupled["timings"]
    iterations, windows = coupled["iterations"], coupled["windows"]
    coupling_work = coupled["window_seconds"] - t.get("lammps", 0.0)
    field = sum(t.get(k, 0.0) for k in FIELD_STAGES)
    per_iteration = coupling_work / iterations
    return {
        "n": bed_atoms(n),
        "steps": steps,
        "windows": windows,
        "iterations": iterations,
        "lammps_step_s": lammps_step,
        "stagger_lammps_per_step_s": t.get("lammps", 0.0) / windows,
        "coupling_iteration_s": per_iteration,
        "field_update_per_step_s": field / windows,
        "per_stage_per_window_s": {k: v / windows for k, v in t.items()},
        "other_per_window_s": (coupling_work - field) / windows,
        "coupling_iteration_over_lammps_step_ratio": per_iteration / lammps_step,
        "field_update_over_lammps_step_ratio": field / windows / lammps_step,
        "window_over_lammps_step_ratio": coupled["window_seconds"] / windows / lammps_step,
        "contacts": last_contacts(coupled_dir / "coupling.csv"),
        "plain_process_s": plain["process_seconds"],
        "coupled_process_s": coupled["process_seconds"],
    }


def run(out_dir: pathlib.Path, quick: bool = False) -> dict:
    """The coupling overhead per iteration and per field update against a plain LAMMPS step, per bed size (module docstring).

    Parameters
    ----------
    out_dir : pathlib.Path
        Where the benchmark's work folder and JSON go.
    quick : bool
        The small, short settings (``sinter bench --quick``).

    Returns
    -------
    dict
        The measurements, as written to ``coupling.json`` (times in s).
    """
    out_dir = pathlib.Path(out_dir)
    work = out_dir / "coupling_runs"
    work.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    cases = [measure_size(n, work) for n in (SIZES_QUICK if quick else SIZES_FULL)]
    result = {"benchmark": "coupling", "quick": quick, "timestep_s": TIMESTEP, "cases": cases}
    for case in cases:
        result[f"coupling_iteration_over_lammps_step_ratio_{case['n']}"] = case["coupling_iteration_over_lammps_step_ratio"]
        result[f"field_update_over_lammps_step_ratio_{case['n']}"] = case["field_update_over_lammps_step_ratio"]
    at_1e4 = [c for c in cases if 5000 < c["n"] < 20000]
    if at_1e4:
        result["issue3_field_update_over_lammps_step_ratio"] = at_1e4[0]["field_update_over_lammps_step_ratio"]
        result["issue3_goal"] = GOAL_FIELD_OVER_STEP
        result["issue3_goal_met"] = at_1e4[0]["field_update_over_lammps_step_ratio"] <= GOAL_FIELD_OVER_STEP
        result["issue16_goal"] = GOAL_FIELD_OVER_STEP_16
        result["issue16_goal_met"] = at_1e4[0]["field_update_over_lammps_step_ratio"] <= GOAL_FIELD_OVER_STEP_16
    result["benchmark_s"] = time.perf_counter() - start
    (out_dir / "coupling.json").write_text(json.dumps(result, indent=2, default=float) + "\n")
    return result


# the README row (_readme.py): the 1e4 bed's field update and whole iteration against one step
HEADLINE = (f"cases[n={bed_atoms(10000)}].field_update_over_lammps_step_ratio",
            f"cases[n={bed_atoms(10000)}].coupling_iteration_over_lammps_step_ratio")
