"""Benchmark: 2 MPI ranks against 1 for a compaction with every effect, and the share of wall time
spent in the global field assembly.

Scene: the compacted-bed compaction of coupler/bench/coupling.py (``write_bed_script``, effects
``all``: current, Joule heat, conduction, softening through the plugin pair style and walls, and
bonds when fixes/fix_bond.py is present; the platen coming down at 0.5 m/s), 20000 spheres
(quick: 4000), STEPS windows of one LAMMPS step each. Each case runs in a child process
(``mpirun -np 2`` from the venv for 2 ranks, the box split across y, ``processors 1 2 1``, so both
ranks hold half of the bed); times are the wall time inside the stagger's windows (max over ranks)
and summary.json ``timings`` / ``timings_per_rank`` ("lammps", "contacts", "assembly", "electric",
"thermal", ...). Beside them, per rank (``ranks_detail``): the CPU time of the process inside the
windows next to their wall time (on 2 ranks of a 2-core machine any other process steals time:
wall minus CPU is time the rank was not running, and MPICH's waiting polls, so a rank's CPU
time includes its waits at collectives), and per field solve (current, heat) the compiled CG's
calls, iterations, and its seconds split into set-up, preconditioner, products, ghost exchanges
and reductions (the exchanges and reductions are where a rank waits for the other). The
assembly share is assembly / window time; it is measured at each size of SIZES so its growth
with N and with ranks shows. The full run adds the 20000 bed on 2 ranks with no ``processors``
line, LAMMPS's own grid, what a user gets (for this bed, whose x extent is the longest, LAMMPS
cuts across x, ``2 by 1 by 1``: one rank boundary across the current's path, not two along it;
``..._processors_211`` keys, named by the grid LAMMPS chose), beside the headline. Every case
records the grid LAMMPS reported (``grid``, from log.lammps). The full run repeats every
configuration REPEATS times, the configurations in turn, and keeps the repeat with the median
window time (``window_s_repeats``: all of them); quick mode runs each once. The ghost cutoff is the shipped
scenes' rule (coupler/bench/coupling.py ``GHOST_CUTOFF``). Goal (issues 8 and 16): speed-up >= 1.6
at 20000 (quick mode measures 4000 only).
Returns and writes ``out_dir/mpi_scaling.json``.
"""
from __future__ import annotations

import json
import pathlib
import re
import time

from coupler.bench.coupling import bed_atoms, run_child, write_bed_script

SIZES_FULL = (4000, 20000)
SIZES_QUICK = (4000,)
STEPS = {4000: 30, 20000: 36}   # windows of one step; 36 at 2e4: 12 (version 1) lasted 0.35-0.6 s, as short as a burst of this shared machine
BENCH_VERSION = 2   # 2: median of REPEATS repeats per configuration, 36 windows at 2e4 (1: one run each, 12)
REPEATS = 3   # full mode: each configuration 3 times, in turn; a case is its median repeat
PLATEN_SPEED = 0.5
GOAL = 1.6
HEADLINE = (f"speedup_2_over_1_ratio_{bed_atoms(SIZES_FULL[-1])}",   # the README row (_readme.py)
            f"lammps_speedup_2_over_1_ratio_{bed_atoms(SIZES_FULL[-1])}")


def _grid(log: pathlib.Path) -> str | None:
    """The processor grid LAMMPS reported in ``log`` ("2 1 1"), None if it says none."""
    found = re.search(r"^\s*(\d+) by (\d+) by (\d+) MPI processor grid", log.read_text(), re.M)
    return " ".join(found.groups()) if found else None


def _case(n: int, ranks: int, work: pathlib.Path, processors: str | None = "1 2 1") -> dict:
    """One run; ``processors`` None: no ``processors`` line (LAMMPS's own grid)."""
    steps = STEPS.get(n, 10)
    name = f"{n}_{ranks}" + ("" if processors == "1 2 1" else "_" + (processors or "default").replace(" ", ""))
    script = write_bed_script(work / f"in.bed_all_{name}", n, "all", steps, platen_speed=PLATEN_SPEED,
                              processors=processors if ranks > 1 else None)
    got = run_child(script, work / f"run_{name}", ranks=ranks, module="coupler.bench.mpi_scaling")
    grid = _grid(work / f"run_{name}" / "log.lammps")
    if ranks > 1 and processors is None:
        processors = grid   # named by the grid LAMMPS chose
    window = got["window_seconds"]
    per_rank = got["timings_per_rank"]
    shares = [{k: v / window for k, v in t.items()} for t in per_rank]
    return {
        "n": bed_atoms(n), "ranks": ranks, "processors": processors if ranks > 1 else None, "grid": grid,
        "windows": got["windows"], "iterations": got["iterations"],
        "window_s": window, "window_per_step_s": window / got["windows"],
        "timings_per_rank": per_rank,
        "share_per_rank": shares,
        "assembly_share": max(s.get("assembly", 0.0) for s in shares),
        "lammps_share": max(s.get("lammps", 0.0) for s in shares),
        "field_solve_share": max(s.get("electric", 0.0) + s.get("thermal", 0.0) for s in shares),
        "process_s": got["process_seconds"],
        "ranks_detail": got["ranks_detail"],
        # per rank: CPU time inside the windows / their wall time (1: never off the CPU)
        "window_cpu_over_wall": [d["window_cpu_s"] / d["window_wall_s"] for d in got["ranks_detail"]],
        **{f"{field}_iterations_per_solve": entry["iterations"] / entry["calls"]
           for field, entry in got["ranks_detail"][0]["solves"].items()},
        # the share of the CG's time spent in ghost exchanges and reductions (waiting, mostly)
        "solve_wait_share": max((sum(f["exchange"] + f["reduce"] for f in d["solves"].values())
                                 / max(sum(f["total"] for f in d["solves"].values()), 1e-300))
                                for d in got["ranks_detail"]),
    }


def _median_case(repeats: list) -> dict:
    """The repeat whose window time is the median (its own stage timings with it), and every
    repeat's window time (``window_s_repeats``, s)."""
    ordered = sorted(repeats, key=lambda c: c["window_s"])
    return {**ordered[len(ordered) // 2], "window_s_repeats": [c["window_s"] for c in repeats]}


def child_main(script: str, out: str) -> None:
    """coupler.bench.coupling's child (one timed run through the Runner), with per rank the
    process CPU time inside the windows and the compiled CG's statistics per field solve added
    to its JSON line as ``ranks_detail`` (instrumentation only: the same methods run).

    Parameters
    ----------
    script : str
        The input script.
    out : str
        The run folder.
    """
    import contextlib
    import io
    import sys

    from mpi4py import MPI

    from coupler import engine as engine_module
    from coupler.bench import coupling
    from coupler.coupling import loop as loop_module

    cpu = {"window_cpu_s": 0.0, "window_wall_s": 0.0}
    solves: dict[str, dict] = {}
    window = loop_module.WindowLoop.window
    solve = engine_module.FieldComm.pcg

    def timed_window(self, *args, **kwargs):
        c0, w0 = time.process_time(), time.perf_counter()
        try:
            return window(self, *args, **kwargs)
        finally:
            cpu["window_cpu_s"] += time.process_time() - c0
            cpu["window_wall_s"] += time.perf_counter() - w0

    def counted_solve(self, *args, **kwargs):
        frame, field = sys._getframe(1), "heat"
        for _ in range(8):   # the caller: the current's solvers, or the heat's step
            if frame is None:
                break
            if frame.f_code.co_name in ("zohdi_current_local", "kirchhoff_current_local"):
                field = "current"
                break
            frame = frame.f_back
        c0 = time.process_time()
        x, status, stats, residual = solve(self, *args, **kwargs)
        keys = ("calls", "iterations", "cpu", "setup", "precondition", "product", "exchange", "reduce", "total")
        entry = solves.setdefault(field, dict.fromkeys(keys, 0))
        entry["calls"] += 1
        entry["cpu"] += time.process_time() - c0
        for key in ("iterations", "setup", "precondition", "product", "exchange", "reduce", "total"):
            entry[key] += stats[key]
        return x, status, stats, residual

    loop_module.WindowLoop.window = timed_window          # instrumentation only
    engine_module.FieldComm.pcg = counted_solve
    captured = io.StringIO()   # the coupling child's RESULT line, completed below
    with contextlib.redirect_stdout(captured):
        coupling.child_main(script, out)
    printed = [line for line in captured.getvalue().splitlines() if line.startswith("RESULT ")]
    detail = {"window_cpu_s": cpu["window_cpu_s"], "window_wall_s": cpu["window_wall_s"], "solves": solves}
    details = MPI.COMM_WORLD.gather(detail, root=0)
    if printed:
        result = json.loads(printed[-1][len("RESULT "):])
        result["ranks_detail"] = details
        print("RESULT " + json.dumps(result), flush=True)


def run(out_dir: pathlib.Path, quick: bool = False) -> dict:
    """The coupled bed on 1 and 2 MPI ranks, per size (module docstring).

    Parameters
    ----------
    out_dir : pathlib.Path
        Where the benchmark's work folder and JSON go.
    quick : bool
        The small, short settings (``sinter bench --quick``).

    Returns
    -------
    dict
        The measurements, as written to ``mpi_scaling.json`` (times in s).
    """
    out_dir = pathlib.Path(out_dir)
    work = (out_dir / "mpi_scaling_runs").resolve()
    work.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    configs = [(n, ranks, "1 2 1") for n in (SIZES_QUICK if quick else SIZES_FULL) for ranks in (1, 2)]
    if not quick:   # the same bed on LAMMPS's own grid (across the current's path: one rank boundary, not two)
        configs.append((SIZES_FULL[-1], 2, None))
    repeats = 1 if quick else REPEATS
    runs = {config: [] for config in configs}
    for _ in range(repeats):   # the configurations in turn, so that a slow spell of this shared machine
        for config in configs:  # falls on one repeat of each rather than on all repeats of one
            n, ranks, processors = config
            runs[config].append(_case(n, ranks, work, processors=processors))
    cases = [_median_case(runs[config]) for config in configs]
    result = {"benchmark": "mpi_scaling", "quick": quick, "cases": cases}
    for c in cases:
        if c["ranks"] > 1 and c["processors"] != "1 2 1":
            one = next(o for o in cases if o["n"] == c["n"] and o["ranks"] == 1)
            split = c["processors"].replace(" ", "")
            result[f"speedup_2_over_1_ratio_{c['n']}_processors_{split}"] = one["window_s"] / c["window_s"]
            lammps_one = max(t["lammps"] for t in one["timings_per_rank"])
            result[f"lammps_speedup_2_over_1_ratio_{c['n']}_processors_{split}"] = (
                lammps_one / max(t["lammps"] for t in c["timings_per_rank"]))
    for n in sorted({c["n"] for c in cases}):
        one = next(c for c in cases if c["n"] == n and c["ranks"] == 1)
        two = next(c for c in cases if c["n"] == n and c["ranks"] == 2 and c["processors"] == "1 2 1")
        result[f"speedup_2_over_1_ratio_{n}"] = one["window_s"] / two["window_s"]
        result[f"assembly_share_1rank_{n}"] = one["assembly_share"]
        result[f"assembly_share_2ranks_{n}"] = two["assembly_share"]
        result[f"lammps_speedup_2_over_1_ratio_{n}"] = (max(t["lammps"] for t in one["timings_per_rank"])
                                                       / max(t["lammps"] for t in two["timings_per_rank"]))
    largest = max(c["n"] for c in cases)
    result["goal_speedup"] = GOAL
    result["goal_met"] = result[f"speedup_2_over_1_ratio_{largest}"] >= GOAL
    result["benchmark_s"] = time.perf_counter() - start
    (out_dir / "mpi_scaling.json").write_text(json.dumps(result, indent=2, default=float) + "\n")
    return result
