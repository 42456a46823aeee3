"""Benchmark: peak memory of a run with every effect against the same run as plain LAMMPS.

Scene: the compacted-bed compaction of coupler/bench/coupling.py (``write_bed_script``, the
platen coming down at 0.5 m/s) with 5e4 spheres (quick: 5e3), STEPS steps, run three ways, each
in a fresh process measured on its own:

- ``lmp``:        effects none, the wheel's LAMMPS binary;
- ``sinter_none``: effects none through ``sinter run`` (Python + liblammps, no field code loaded);
- ``sinter_all``: effects all through ``sinter run``: current, Joule heat, conduction, softening
  (plugin pair style and walls) and, when fixes/fix_bond.py is present, bonds.

How peak memory is measured, and why so: Linux carries a process's resident high-water mark
across ``exec`` (``getrusage(RUSAGE_SELF).ru_maxrss`` of a fresh child starts at its parent's
peak, and ``RUSAGE_CHILDREN`` is the largest child waited for so far), so neither tells a small
child of a big parent apart. Each ``sinter run`` child reads its own ``VmHWM`` from
``/proc/self/status`` (the peak of this process image only) at stages of the run
(``STAGES``) and at exit. The LAMMPS binary cannot read its own, so a small Python probe forks,
execs the binary and takes the child's ``ru_maxrss`` from ``wait4``: that value is max(the probe's
own resident size at the fork, the binary's peak), exact when it exceeds the probe's (checked).

Reported: the peak RSS of each (MiB), the ratios all / lmp (issue 16's goal <= 2.0, its moonshot
and issue 11's goal 1.5) and all / sinter_none, the estimated per-particle cost
(all - none) / N, and per stage the resident size and high-water mark of both sinter runs and the
C allocator's bytes in use and the free chunks it keeps (``heap_kib``: which part of the resident
size is data, which fragmentation). Where the memory goes: docs/profile_memory.md.
Returns and writes ``out_dir/memory.json``.
"""
from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import time

from coupler.bench.coupling import bed_atoms, env, run_child, write_bed_script

BENCH_VERSION = 3         # 2: each process measured on its own (VmHWM), stages (with the heap figures since);
                          # 3: the coupled script with LAMMPS's default ghost cutoff, as the plain one
N_FULL, N_QUICK = 50000, 5000
STEPS = 10
PLATEN_SPEED = 0.5        # m/s down: a compaction, so contacts and fields keep changing
GOAL = 1.5                # issue 11 (issue 16's moonshot)
GOAL_16 = 2.0             # issue 16's goal
HEADLINE = ("all_over_plain_ratio", "peak_rss_mib.sinter_all", "peak_rss_mib.lmp")
# the child's stages: after the imports a run needs, after LAMMPS's atoms exist, after the
# project's plugin is loaded, after the coupled run's set-up, after the first window, at exit
STAGES = ("imports", "atoms", "plugin", "setup", "window_1", "exit")


def process_memory_kib() -> dict:
    """This process's resident size now and its high-water mark (KiB), from /proc/self/status.

    ``VmHWM`` belongs to the process image (it restarts at ``exec``), unlike ``ru_maxrss``.

    Returns
    -------
    dict
        ``rss`` and ``hwm`` (KiB).
    """
    fields = {}
    with open("/proc/self/status") as status:
        for line in status:
            key, _, value = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                fields[key] = int(value.split()[0])
    return {"rss": fields["VmRSS"], "hwm": fields["VmHWM"]}


def heap_kib() -> dict:
    """The C allocator's view (glibc ``mallinfo2``, KiB): ``heap_in_use`` (bytes handed out,
    heap and mmapped chunks: numpy, LAMMPS, the plugin alike) and ``heap_free`` (free chunks the
    allocator keeps in its heap, resident once touched: fragmentation, part of VmRSS but used by
    nobody). Empty where mallinfo2 is missing (not glibc, or glibc < 2.33).

    Returns
    -------
    dict
        ``heap_in_use`` and ``heap_free`` (KiB), or empty.
    """
    import ctypes

    class MallInfo2(ctypes.Structure):
        _fields_ = [(name, ctypes.c_size_t) for name in ("arena", "ordblks", "smblks", "hblks", "hblkhd",
                                                         "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]

    try:
        mallinfo2 = ctypes.CDLL(None).mallinfo2
    except (OSError, AttributeError):
        return {}
    mallinfo2.restype = MallInfo2
    info = mallinfo2()
    return {"heap_in_use": (info.uordblks + info.hblkhd) // 1024, "heap_free": info.fordblks // 1024}


class StageProbe:
    """Records :func:`process_memory_kib` once per stage, the first time it is reached."""

    def __init__(self):
        self.seen: dict[str, dict] = {}

    def mark(self, stage: str) -> None:
        """Record the memory at ``stage`` unless it was recorded already.

        Parameters
        ----------
        stage : str
        """
        if stage not in self.seen:
            self.seen[stage] = {**process_memory_kib(), **heap_kib()}

    def table(self) -> dict:
        """The stages reached, in the order they were, each ``{"rss": KiB, "hwm": KiB}`` and
        :func:`heap_kib`'s ``heap_in_use``, ``heap_free`` (KiB).

        Returns
        -------
        dict
        """
        return dict(self.seen)


def child_main(script: str, out: str) -> None:
    """Run ``script`` with the Runner, recording the memory at each of ``STAGES``; print one JSON
    line (rank 0): summary.json plus ``stages`` and ``peak_rss_kib`` (the sum over ranks of each
    rank's VmHWM at exit).

    Parameters
    ----------
    script : str
        The input script.
    out : str
        The run folder.
    """
    probe = StageProbe()
    from mpi4py import MPI

    from coupler import engine as engine_module
    from coupler import lammps_view
    from coupler.coupling import loop as loop_module
    from coupler.runner import Runner

    probe.mark("imports")
    command, window, start_run = (engine_module.Engine.command, loop_module.WindowLoop.window,
                                  lammps_view.LammpsView.start_run)

    def probed_command(self, line, *args, **kwargs):
        done = command(self, line, *args, **kwargs)
        word = line.split()[0] if line.split() else ""
        if word in ("create_atoms", "read_data", "read_restart"):
            probe.mark("atoms")
        elif word == "plugin":
            probe.mark("plugin")
        return done

    def probed_window(self, *args, **kwargs):
        done = window(self, *args, **kwargs)
        probe.mark("window_1")
        return done

    def probed_start_run(self, *args, **kwargs):
        done = start_run(self, *args, **kwargs)
        probe.mark("setup")
        return done

    # instrumentation only: the same methods run, the probe reads /proc after them
    engine_module.Engine.command = probed_command
    loop_module.WindowLoop.window = probed_window
    lammps_view.LammpsView.start_run = probed_start_run
    status = Runner(pathlib.Path(script), pathlib.Path(out), quiet=True, progress=False).execute()
    probe.mark("exit")
    comm = MPI.COMM_WORLD
    peak = comm.allreduce(probe.seen["exit"]["hwm"], op=MPI.SUM)
    if comm.Get_rank() == 0:
        summary = json.loads((pathlib.Path(out) / "summary.json").read_text())
        summary.update(stages=probe.table(), peak_rss_kib=peak, status=status,
                       modules=sorted(m for m in sys.modules if "." not in m))
        print("RESULT " + json.dumps(summary), flush=True)


# The probe forks and execs ``command`` (no vfork: the child's inherited high-water mark is the
# probe's own small one), and prints the exit code, the child's ru_maxrss from wait4 (KiB), the
# probe's VmHWM at the fork (KiB) and the wall time.
_EXEC_PROBE = """
import os, sys, time
with open('/proc/self/status') as f:
    own = int(next(l for l in f if l.startswith('VmHWM:')).split()[1])
start = time.perf_counter()
pid = os.fork()
if pid == 0:
    try:
        os.execv(sys.argv[1], sys.argv[1:])
    finally:
        os._exit(127)
_, status, usage = os.wait4(pid, 0)
print(os.waitstatus_to_exitcode(status), usage.ru_maxrss, own, time.perf_counter() - start)
"""


def exec_peak_kib(command: list[str], folder: pathlib.Path, environment: dict | None = None) -> tuple[int, float]:
    """Peak RSS (KiB) and wall time of the executable ``command`` run in ``folder`` (module docstring).

    Parameters
    ----------
    command : list of str
        An executable (absolute path) and its arguments.
    folder : pathlib.Path
        The working folder (created).
    environment : dict, optional
        The child's environment (default: the benchmark's).

    Returns
    -------
    (int, float)
        Peak RSS (KiB) and wall time (s).

    Raises
    ------
    RuntimeError
        The command failed, or its peak was not above the probe's own (then it is not measured).
    """
    folder.mkdir(parents=True, exist_ok=True)
    out = subprocess.run([sys.executable, "-c", _EXEC_PROBE] + list(command), cwd=folder,
                         env=environment or env(), capture_output=True, text=True, check=True)
    code, peak, own, seconds = out.stdout.split()
    if code != "0":
        raise RuntimeError(f"{command[0]} failed ({code}) in {folder}:\n{out.stderr[-2000:]}")
    if int(peak) <= int(own):
        raise RuntimeError(f"{command[0]}: peak {peak} KiB not above the probe's own {own} KiB: not measured")
    return int(peak), float(seconds)


def lmp_command(script: pathlib.Path) -> tuple[list[str], dict]:
    """The wheel's LAMMPS binary with ``-in script`` and the environment its ``lmp`` launcher
    gives it (the launcher is a Python script: measuring it would measure Python).

    Parameters
    ----------
    script : pathlib.Path

    Returns
    -------
    (list of str, dict)
        The command and its environment.
    """
    import lammps  # noqa: F401  (the binary sits in the package folder)
    from importlib import metadata

    binary = pathlib.Path(lammps.__file__).with_name("lmp")
    environment = env()
    mpich = [p for p in (metadata.files("mpich") or []) if "libmpi.so" in str(p)]
    if mpich:
        found = str(pathlib.Path(mpich[0].locate()).parent)
        environment["LD_LIBRARY_PATH"] = os.pathsep.join(filter(None, [environment.get("LD_LIBRARY_PATH"), found]))
    return [str(binary), "-in", str(script), "-screen", "none", "-nocite", "-log", "log.lammps"], environment


def run(out_dir: pathlib.Path, quick: bool = False) -> dict:
    """Peak memory (KiB) of lmp, of sinter run without effects and with all effects (module docstring).

    Parameters
    ----------
    out_dir : pathlib.Path
        Where the benchmark's work folder and JSON go.
    quick : bool
        The small, short settings (``sinter bench --quick``).

    Returns
    -------
    dict
        The measurements, as written to ``memory.json`` (times in s).
    """
    out_dir = pathlib.Path(out_dir)
    work = (out_dir / "memory_runs").resolve()
    work.mkdir(parents=True, exist_ok=True)
    n = N_QUICK if quick else N_FULL
    start = time.perf_counter()
    plain = write_bed_script(work / "in.bed_none", n, "none", STEPS, platen_speed=PLATEN_SPEED)
    # the bonds' ghost cutoff as sinter/bond asks for it (2 R (1 + rupture), which LAMMPS's
    # default ghost cutoff covers): the plain and the coupled script then share their
    # comm_modify line (the coupling bench's default, the scenes' rule 0.173 m, would hold a few more)
    coupled = write_bed_script(work / "in.bed_all", n, "all", STEPS, platen_speed=PLATEN_SPEED,
                               bond_ghost_cutoff=None)
    lmp, lmp_env = lmp_command(plain)
    lmp_kib, lmp_s = exec_peak_kib(lmp, work / "lmp", environment=lmp_env)
    none = run_child(plain, work / "sinter_none", module="coupler.bench.memory")
    every = run_child(coupled, work / "sinter_all", module="coupler.bench.memory")
    mib = 1.0 / 1024.0
    stage_mib = {name: {stage: {k: v * mib for k, v in values.items()} for stage, values in got["stages"].items()}
                 for name, got in (("sinter_none", none), ("sinter_all", every))}
    result = {
        "benchmark": "memory", "quick": quick, "n": bed_atoms(n), "steps": STEPS,
        "effects": every["effects"],
        "peak_rss_mib": {"lmp": lmp_kib * mib, "sinter_none": none["peak_rss_kib"] * mib,
                         "sinter_all": every["peak_rss_kib"] * mib},
        "stages_mib": stage_mib,
        "process_s": {"lmp": lmp_s, "sinter_none": none["process_seconds"], "sinter_all": every["process_seconds"]},
        "all_over_plain_ratio": every["peak_rss_kib"] / lmp_kib,
        "all_over_sinter_none_ratio": every["peak_rss_kib"] / none["peak_rss_kib"],
        "fields_bytes_per_particle": (every["peak_rss_kib"] - none["peak_rss_kib"]) * 1024.0 / bed_atoms(n),
        "goal_all_over_plain": GOAL,
        "goal_met": every["peak_rss_kib"] / lmp_kib <= GOAL,
        "issue16_goal_all_over_plain": GOAL_16,
        "issue16_goal_met": every["peak_rss_kib"] / lmp_kib <= GOAL_16,
        "modules_not_needed": {name: sorted(set(got["modules"]) & {"scipy", "MDAnalysis", "matplotlib", "pandas"})
                               for name, got in (("sinter_none", none), ("sinter_all", every))},
        "iterations": every["iterations"], "windows": every.get("coupling_steps"),
    }
    result["benchmark_s"] = time.perf_counter() - start
    (out_dir / "memory.json").write_text(json.dumps(result, indent=2, default=float) + "\n")
    return result
