"""Benchmark: the default scene (in.zohdi2014) with every effect against the same scene
mechanics-only (``-var effects none``): the same script, the same machine, one benchmark run.

Variants, each a whole ``sinter run`` process on one rank (as a user runs it), interleaved
(A B C, C B A, ...) so that slow drifts of a shared machine hit all alike:

- ``mechanics_only``: ``-var effects none`` (plain LAMMPS through the runner, no sinter fix);
- ``all_effects``: every effect (current, Joule heat, conduction, softening, bonds), the stagger
  with the cubic predictor and early rejection (``-var stagger_predictor cubic -var
  stagger_early_reject yes``);
- ``all_effects_paper``: the same with ``-var stagger_predictor none -var stagger_early_reject no``,
  the paper's Algorithm 1 (every window's first iterate is the accepted state, a window is
  rejected at K_d only).

Per run: the process wall time and CPU time (user + system of the child), and from the run's own
files (``--log-windows``: LAMMPS's output of every stagger pass goes to log.windows.lammps) where
the wall time went, in parts that add up to it:

- ``lammps_stepping_s``: LAMMPS's own "Loop time" of its steps -- the plain runs' (log.lammps,
  without the coupled runs' closing lines, which the coupler writes with its own wall time) and
  every stagger pass's (log.windows.lammps);
- ``lammps_pass_overhead_s``: the stagger's ``lammps`` timer (its ``run N pre no post no``
  commands) minus the passes' loop time: per pass, LAMMPS's output set-up (thermo evaluated),
  its closing statistics and the command itself;
- ``fields_s``: every sinter fix's timer and the contact graph's (contacts, assembly, current,
  heat, softening, bonds; ``forces``, the per-step Python forces, run inside LAMMPS's steps and
  are part of the stepping);
- ``checkpoint_s``: the windows' snapshots and their restores (iterations K > 1, rejections);
- ``accepted_output_s``: what an accepted window writes: coupling.csv (its measures and the
  fixes' columns), dumps, fix print, thermo, checkpoint files;
- ``stagger_rest_s``: the rest of the coupled runs (their wall time in summary.json minus the
  four above): the loop's by-tag gathers of the iterates, the error measures, hooks' dispatch;
- ``outside_runs_s``: the process wall time minus the plain runs' loop and the coupled runs:
  start-up (Python, LAMMPS, the plugin), the script's commands, LAMMPS's set-ups of plain runs.

Counts: mechanics steps accepted and run (re-runs included), LAMMPS passes (and the count the
coupler keeps, summary.json ``lammps_passes``), windows, stagger iterations, iterations inferred
(``exact_repeat``), rejections. Reported: the medians, and the ratios all_effects /
mechanics_only and all_effects_paper / mechanics_only of wall time and of CPU time, and of the
fastest repeats' wall times (``*_fastest_wall_ratio``: noise only slows a run); the goal of
issue 16 (<= 3, moonshot 2) is judged on all_effects_paper, what the default scene runs
(``goal_met``), the predictor variant apart (``predictor_goal_met``). ``--quick``: the reduced
scene of the reliability tests (60 spheres, short phases), one repeat: a smoke run of this
pipeline, not a measurement.
"""
from __future__ import annotations

import json
import os
import re
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

from coupler.bench._provenance import stamp
from coupler.inputs import CODE_ROOT, bundled_inputs

BENCH_VERSION = 3
GOAL = 3.0
MOONSHOT = 2.0
# the README row (_readme.py): the medians, and the paper's scheme over its fastest runs (this
# machine's bursts only ever slow a run, so the fastest of five is the nearest to a quiet machine;
# both variants are treated alike)
HEADLINE = ("paper_over_mechanics_wall_ratio", "all_over_mechanics_wall_ratio",
            "paper_over_mechanics_fastest_wall_ratio")
# five repeats, the variants' order alternating: this shared machine has bursts that slow one run
# by up to 60% (measured: mechanics-only 6.7 s standalone, 11 s in one repeat); a median of five
# survives two such runs
FULL = {"variables": {}, "repeats": 5}
QUICK = {"variables": {"N": 60, "box_half_width": 0.3, "pour_time": 0.3, "hold_time": 0.05, "release_time": 0.1},
         "repeats": 1}
VARIANTS = {"mechanics_only": {"effects": "none"},
            "all_effects": {"stagger_predictor": "cubic", "stagger_early_reject": "yes"},
            "all_effects_paper": {"stagger_predictor": "none", "stagger_early_reject": "no"}}
LOOP_TIME = re.compile(r"^Loop time of ([0-9.eE+-]+) on \d+ procs for (\d+) steps", re.M)


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(CODE_ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["OMP_NUM_THREADS"] = "1"
    return env


#: summary.json timers that are not field work: LAMMPS's passes, the Python forces inside its
#: steps, the windows' snapshots/restores, an accepted window's output
NOT_FIELD_TIMERS = ("lammps", "forces", "checkpoint", "accepted_output")


def loop_times(folder: Path) -> dict:
    """LAMMPS's "Loop time" lines of a run folder: log.lammps and log.windows.lammps (written with
    ``--log-windows``).

    Parameters
    ----------
    folder : pathlib.Path
        A ``sinter run`` output folder.

    Returns
    -------
    dict
        ``log_loop_s`` (s) and ``log_steps`` of log.lammps (a coupled run's line there is the
        coupler's, its wall time); ``windows_loop_s`` (s), ``windows_steps`` and
        ``windows_passes`` of the stagger's passes.
    """
    out = {}
    for name, key in (("log.lammps", "log"), ("log.windows.lammps", "windows")):
        path = folder / name
        found = LOOP_TIME.findall(path.read_text()) if path.exists() else []
        out[f"{key}_loop_s"] = sum(float(s) for s, _ in found)
        out[f"{key}_steps"] = sum(int(n) for _, n in found)
        out[f"{key}_passes"] = len(found)
    return out


def breakdown(wall: float, summary: dict, logs: dict) -> dict:
    """Where a run's wall time went (module docstring), parts adding up to ``wall``.

    Parameters
    ----------
    wall : float
        The process wall time (s).
    summary : dict
        Its summary.json.
    logs : dict
        :func:`loop_times` of its folder.

    Returns
    -------
    dict
        Seconds by part (``*_s``) and the steps run.
    """
    timings = summary.get("timings", {})
    coupled = summary.get("coupled_run_seconds", 0.0)
    # log.lammps holds one closing line per coupled run, with the coupler's wall time of it
    plain_loop = max(logs["log_loop_s"] - coupled, 0.0) if coupled else logs["log_loop_s"]
    passes_s = timings.get("lammps", 0.0)
    fields = sum(v for k, v in timings.items() if k not in NOT_FIELD_TIMERS)
    checkpoint = timings.get("checkpoint", 0.0)
    output = timings.get("accepted_output", 0.0)
    parts = {
        "lammps_stepping_s": plain_loop + logs["windows_loop_s"],
        "lammps_pass_overhead_s": passes_s - logs["windows_loop_s"],
        "fields_s": fields,
        "checkpoint_s": checkpoint,
        "accepted_output_s": output,
        "stagger_rest_s": coupled - passes_s - fields - checkpoint - output,
        "outside_runs_s": wall - plain_loop - coupled,
    }
    # log.lammps's steps: the plain runs' and the coupled runs' accepted ones
    parts["steps_run"] = logs["log_steps"] - summary.get("coupled_steps_accepted", 0) + logs["windows_steps"]
    return parts


def measure_run(script: Path, folder: Path, variables: dict) -> dict:
    """One ``sinter run`` process, timed, and the breakdown of its time (module docstring).

    Parameters
    ----------
    script : pathlib.Path
        The scene.
    folder : pathlib.Path
        Its output folder (replaced).
    variables : dict
        ``-var NAME VALUE`` pairs.

    Returns
    -------
    dict
        Seconds (wall, CPU and the breakdown), counts (steps, windows, iterations, passes).
    """
    args = [sys.executable, "-m", "coupler", "run", str(script), "--out", str(folder), "--quiet", "--force",
            "--log-windows"]
    for name, value in variables.items():
        args += ["-var", name, str(value)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    # run from the work folder: a `coupler` folder in the caller's working directory would shadow CODE_ROOT
    done = subprocess.run(args, env=_env(), capture_output=True, text=True, cwd=folder.parent)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise RuntimeError(f"sinter run {script.name} {variables} failed ({done.returncode}): {done.stderr[-2000:]}")
    summary = json.loads((folder / "summary.json").read_text())
    logs = loop_times(folder)
    parts = breakdown(wall, summary, logs)
    return {
        "wall_s": wall,
        "cpu_s": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime),
        **{k: v for k, v in parts.items() if k.endswith("_s")},
        "timings_s": summary.get("timings", {}),
        "steps_accepted": summary.get("lammps_steps"),
        "steps_run": parts["steps_run"],
        "passes": logs["windows_passes"],
        "passes_counted": summary.get("lammps_passes", 0),
        "windows": summary.get("coupling_steps", 0),
        "iterations": summary.get("iterations", 0),
        "inferred_iterations": summary.get("inferred_iterations", 0),
        "cycle_inferred_iterations": summary.get("cycle_inferred_iterations", 0),
        "rejections": summary.get("rejections", 0),
        "predictor": summary.get("stagger", {}).get("predictor"),
    }


def _median_run(runs: list[dict]) -> dict:
    """Key by key, the median over repeats (numbers), or the first run's value."""
    out = {}
    for key, value in runs[0].items():
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            out[key] = statistics.median(r[key] for r in runs)
        elif isinstance(value, dict):
            out[key] = {k: statistics.median(r[key].get(k, 0.0) for r in runs) for k in value}
        else:
            out[key] = value
    return out


def run(out_dir: Path, quick: bool = False) -> dict:
    """The default scene, all effects against mechanics-only (module docstring).

    Parameters
    ----------
    out_dir : pathlib.Path
        Where the work folders go (``out_dir/scene/``); the caller writes ``scene.json``.
    quick : bool
        The reduced scene, one repeat (a smoke run).

    Returns
    -------
    dict
        Per variant the median run (:func:`measure_run`) and every repeat; the ratios
        all_effects / mechanics_only of wall and CPU time (and the same for the paper's scheme),
        the goal, and the provenance (coupler.bench._provenance.py).
    """
    settings = QUICK if quick else FULL
    script = bundled_inputs() / "in.zohdi2014"
    work = Path(out_dir) / "scene"
    work.mkdir(parents=True, exist_ok=True)
    runs = {name: [] for name in VARIANTS}
    for k in range(settings["repeats"]):
        order = list(VARIANTS) if k % 2 == 0 else list(reversed(VARIANTS))
        for name in order:
            variables = {**settings["variables"], **VARIANTS[name]}
            runs[name].append(measure_run(script, (work / f"{name}_{k}").resolve(), variables))
    median = {name: _median_run(r) for name, r in runs.items()}
    base = median["mechanics_only"]
    fastest = {name: min(r["wall_s"] for r in rs) for name, rs in runs.items()}
    result = {
        "benchmark": "scene",
        "scene": "in.zohdi2014",
        "variables": settings["variables"],
        "repeats": settings["repeats"],
        "quick": quick,
        "variants": VARIANTS,
        "median": median,
        "runs": runs,
        "all_over_mechanics_wall_ratio": median["all_effects"]["wall_s"] / base["wall_s"],
        "all_over_mechanics_cpu_ratio": median["all_effects"]["cpu_s"] / base["cpu_s"],
        "paper_over_mechanics_wall_ratio": median["all_effects_paper"]["wall_s"] / base["wall_s"],
        "paper_over_mechanics_cpu_ratio": median["all_effects_paper"]["cpu_s"] / base["cpu_s"],
        "paper_over_mechanics_fastest_wall_ratio": fastest["all_effects_paper"] / fastest["mechanics_only"],
        "all_over_mechanics_fastest_wall_ratio": fastest["all_effects"] / fastest["mechanics_only"],
        "goal_ratio": GOAL,
        "moonshot_ratio": MOONSHOT,
    }
    # the goal is the default scene's, and the default scene runs the paper's Algorithm 1
    # (lammps_inputs/zohdi2014_stagger.in: predictor none); the predictor variant is reported apart
    result["goal_met"] = result["paper_over_mechanics_wall_ratio"] <= GOAL
    result["predictor_goal_met"] = result["all_over_mechanics_wall_ratio"] <= GOAL
    result.update(stamp("scene", BENCH_VERSION, quick))
    return result


def _run_text(run: dict) -> str:
    """One variant's median run as a sentence fragment: wall, CPU, the parts and the counts."""
    fields = ", ".join(f"{k} {v:.2f}" for k, v in run["timings_s"].items() if k not in NOT_FIELD_TIMERS)
    text = (f"{run['wall_s']:.1f} s wall ({run['cpu_s']:.1f} s CPU) = LAMMPS stepping {run['lammps_stepping_s']:.1f} s "
            f"({run['steps_run']} steps run for {run['steps_accepted']} accepted)")
    if run["windows"]:
        text += (f" + per-pass `run` overhead {run['lammps_pass_overhead_s']:.2f} s ({run['passes']} passes over "
                 f"{run['windows']} windows, {run['iterations']} iterations of which {run['inferred_iterations']} "
                 f"inferred{_cycle_text(run)}, {run['rejections']} rejections) + field work {run['fields_s']:.1f} s ({fields}) + "
                 f"window snapshots/restores {run['checkpoint_s']:.2f} s + accepted-window output "
                 f"{run['accepted_output_s']:.2f} s + the rest of the stagger {run['stagger_rest_s']:.2f} s")
    return text + f" + outside the runs (start-up, set-up) {run['outside_runs_s']:.1f} s"


def _cycle_text(run: dict) -> str:
    """The inferred iterations that ended 2-cycling windows (JSON of older runs: none recorded)."""
    n = run.get("cycle_inferred_iterations")
    return f" ({n} of them ending windows caught in an exact 2-cycle)" if n else ""


def paragraph(data: dict | None, measured_at: str = "", flag: str = "") -> list[str]:
    """Where the default scene's time goes, as the README says it (coupler/bench/_readme.py).

    Parameters
    ----------
    data : dict or None
        scene.json.
    measured_at : str
        Commit, date and cores of the measurement.
    flag : str
        Why it is not a current measurement ('' when it is one).

    Returns
    -------
    list of str
        Markdown lines (none without a median of this benchmark version).
    """
    if not data or "median" not in data:
        return []
    m = data["median"]
    if "lammps_pass_overhead_s" not in m["mechanics_only"]:   # an older version's parts did not add up
        return [f"Where the default scene's time goes: not shown ({flag or 'an older scene.json'}; "
                "re-measure with `sinter bench scene`); [profile_scene.md](profile_scene.md) profiles it.", ""]
    if m["mechanics_only"]["wall_s"] > 1.5 * m["mechanics_only"]["cpu_s"]:   # one rank: wall ~ CPU when idle
        flag = (flag + "; " if flag else "") + ("**the machine was busy (wall time far above CPU time): the CPU "
                                                 "ratios are the better estimate**")
    return [f"Where the default scene's time goes (`sinter bench scene`, median of {data['repeats']}, "
            f"{measured_at}{'; ' + flag if flag else ''}; parts add up to the wall time, "
            f"[profile_scene.md](profile_scene.md) profiles it): mechanics-only "
            f"{_run_text(m['mechanics_only'])}. The paper's Algorithm 1 (the default scene: "
            f"`predictor none`): {_run_text(m['all_effects_paper'])}. With the predictor "
            f"(`-var stagger_predictor {m['all_effects']['predictor']} -var stagger_early_reject yes`): "
            f"{_run_text(m['all_effects'])}.", ""]
