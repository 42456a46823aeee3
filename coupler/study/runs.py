"""Running one setting of the study (a real ``sinter run`` in a subprocess) and reading back what the
error measures need: the final state at full precision, coupling.csv, summary.json and the
scene's trajectory dump.
"""
from __future__ import annotations

import json
import math
import os
import resource
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coupler.study.ladder import CODE_ROOT, Setting

FINAL_DUMP = "study_final.lammpstrj"


def has_temperature(script: Path, variables) -> bool:
    """Whether the scene declares sinter/thermal (read ahead as the runner does).

    Parameters
    ----------
    script : pathlib.Path
        The LAMMPS input script.
    variables : list of list of str
        ``-var`` lists.

    Returns
    -------
    bool
    """
    from coupler.script import scan

    return any("sinter/thermal" in cmd.text for cmd in scan(script, variables).commands)


def reads_variable(script: Path, variables, name: str) -> bool:
    """Whether the script (or an include the read-ahead resolves) refers to variable ``name``.

    Parameters
    ----------
    script : pathlib.Path
        The LAMMPS input script.
    variables : list of list of str
        ``-var`` lists.
    name : str

    Returns
    -------
    bool
    """
    from coupler.script import scan

    refs = ("${" + name + "}", "v_" + name, "$(v_" + name)
    return any(any(ref in cmd.text for ref in refs) for cmd in scan(script, variables).commands)


def index_value(script: Path, variables, name: str) -> str | None:
    """The value of an ``index`` variable: the ``-var`` given, else the script's own
    ``variable NAME index VALUE`` (read ahead as the runner does); None if neither.

    Parameters
    ----------
    script : pathlib.Path
        The LAMMPS input script.
    variables : list of list of str
        ``-var`` lists.
    name : str

    Returns
    -------
    str or None
    """
    from coupler.script import scan

    given = [v[1] for v in variables if v[0] == name and len(v) > 1]
    if given:
        return given[-1]
    for cmd in scan(script, variables).commands:
        words = cmd.text.split()
        if words[:3] == ["variable", name, "index"] and len(words) > 3:
            return words[3]
    return None


def write_wrapper(run_dir: Path, script: Path, temperature: bool) -> Path:
    """A script that includes the user's and dumps the final state at full precision (the scene's
    own dumps print 6 digits, too few for errors below 1e-6). It lies beside the run folder (a run
    folder may not hold its own script).

    Parameters
    ----------
    run_dir : pathlib.Path
        The run folder.
    script : pathlib.Path
        The user's script.
    temperature : bool
        Whether to dump d_temperature too.

    Returns
    -------
    pathlib.Path
        The wrapper script, ``run_dir`` + ``.in``.
    """
    columns = "id radius x y z" + (" d_temperature" if temperature else "")
    path = run_dir.with_name(run_dir.name + ".in")
    path.write_text(f"include {script.resolve()}\n"
                    f"write_dump all custom {FINAL_DUMP} {columns} modify sort id format float %.17g\n")
    return path


def slug(name: str) -> str:
    """A folder name for a setting's name.

    Parameters
    ----------
    name : str

    Returns
    -------
    str
        Letters, digits, "." and "-" kept, the rest "_".
    """
    return "".join(c if c.isalnum() or c in ".-" else "_" for c in name)


def script_timestep(run_dir: Path) -> float:
    """The mechanics step (s) the script set: the last ``timestep VALUE`` LAMMPS echoed to
    log.lammps before its first ``run`` (the echo shows the value after substitution).

    Parameters
    ----------
    run_dir : pathlib.Path
        The run folder.

    Returns
    -------
    float
        s; NaN if the log has none.
    """
    value = math.nan
    for line in (run_dir / "log.lammps").read_text().splitlines():
        words = line.split()
        if words[:1] == ["run"]:
            break
        if len(words) == 2 and words[0] == "timestep":
            try:
                value = float(words[1])
            except ValueError:
                continue
    return value


def run_setting(setting: Setting, script: Path, base_variables, out_dir: Path, temperature: bool,
                scale=None, reuse: bool = False, timeout: float = 1800.0) -> dict:
    """One ``sinter run`` in a subprocess (a fresh LAMMPS and Python state, as a user gets).

    Parameters
    ----------
    setting : Setting
    script : Path
        The scene.
    base_variables : list of [name, value]
        The scene's ``-var`` list (the setting adds its own).
    out_dir : Path
        The study folder; the run goes to ``out_dir/runs/<slug of the name>``.
    temperature : bool
        Whether the final dump has a temperature column.
    scale : coupler.study.ladder.StepScale, optional
        How the script's steps_per_contact sets its step (for a setting with a step).
    reuse : bool
        Take the run folder's finished run instead of running it again, if it ran with the same
        ``-var`` list (recorded beside it) and finished; its cost is the one recorded then.
    timeout : float
        s.

    Returns
    -------
    dict
        summary.json, plus ``script_step`` (the script's mechanics step, s), ``process_seconds`` (the subprocess's wall time, s), ``cpu_seconds`` (its
        CPU time, s: the cost on a machine shared with other work) and ``run_dir``.
    """
    run_dir = out_dir / "runs" / slug(setting.name)
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    settings = setting.variables(base_variables, scale)
    record = run_dir.with_name(run_dir.name + ".var")     # the -var list it ran with
    cost = run_dir.with_name(run_dir.name + ".cpu")       # the process's CPU time (s)
    if reuse and record.exists() and cost.exists() and (run_dir / "summary.json").exists() \
            and json.loads(record.read_text()) == settings:
        summary = json.loads((run_dir / "summary.json").read_text())
        if summary.get("exit") == "ok":
            summary.update(process_seconds=summary["wall_seconds"], cpu_seconds=float(cost.read_text()),
                           run_dir=run_dir, script_step=script_timestep(run_dir), reused=True)
            return summary
    wrapper = write_wrapper(run_dir, script, temperature)
    # --force: the folder is the study's own, it may hold a run of an earlier study
    argv = [sys.executable, "-m", "coupler", "run", str(wrapper), "--out", str(run_dir), "--quiet", "--force"]
    for name_values in settings:
        argv += ["-var", *name_values]
    record.unlink(missing_ok=True)
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env["PYTHONPATH"] = str(CODE_ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    start, cpu_start = time.perf_counter(), _children_cpu()
    proc = subprocess.run(argv, cwd=run_dir.parent, env=env, capture_output=True, text=True, timeout=timeout)
    elapsed, cpu = time.perf_counter() - start, _children_cpu() - cpu_start
    run_dir.with_name(run_dir.name + ".stderr").write_text(proc.stderr)
    if proc.returncode != 0:
        raise RuntimeError(f"{setting.name}: sinter run failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    # beside the folder: its CPU time and its settings, so that --reuse can take it as it is
    cost.write_text(f"{cpu!r}\n")
    record.write_text(json.dumps(settings) + "\n")
    summary = json.loads((run_dir / "summary.json").read_text())
    summary["process_seconds"] = elapsed
    summary["cpu_seconds"] = cpu
    summary["run_dir"] = run_dir
    summary["script_step"] = script_timestep(run_dir)
    return summary


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


@dataclass
class RunData:
    """What the error measures read from one run (arrays sorted by atom id; SI units).

    Parameters
    ----------
    ids : ndarray of int
        (n,) atom IDs.
    radius : ndarray
        (n,) radii (m).
    positions : ndarray
        (n, 3) final positions (m).
    temperature : ndarray or None
        (n,) final temperatures (K).
    coupling : dict of str to ndarray
        coupling.csv columns.
    summary : dict
        summary.json.
    frames : list of (float, ndarray, ndarray, ndarray)
        The trajectory: time (s), ids, radii (m), positions (m).
    """

    ids: np.ndarray                  # (n,)
    radius: np.ndarray               # (n,) m
    positions: np.ndarray            # (n, 3) m, final state
    temperature: np.ndarray | None   # (n,) K, final state
    coupling: dict                   # coupling.csv columns (time, volume_fraction, theta_mean, ...)
    summary: dict                    # summary.json
    frames: list                     # [(time s, ids, radius, positions)] of the trajectory dump


def read_final(path: Path) -> dict:
    """The columns of a one-frame LAMMPS text dump, sorted by id.

    Parameters
    ----------
    path : pathlib.Path

    Returns
    -------
    dict of str to ndarray
    """
    lines = path.read_text().splitlines()
    header = next(k for k, line in enumerate(lines) if line.startswith("ITEM: ATOMS"))
    names = lines[header].split()[2:]
    table = np.loadtxt(lines[header + 1:], ndmin=2)
    table = table[np.argsort(table[:, names.index("id")])]
    return {name: table[:, k] for k, name in enumerate(names)}


def read_frames(path: Path) -> list[tuple[int, dict]]:
    """Every frame of a LAMMPS text dump: [(step, {column: array sorted by id})].

    Parameters
    ----------
    path : pathlib.Path

    Returns
    -------
    list of (int, dict of str to ndarray)
    """
    frames = []
    lines = path.read_text().splitlines()
    k = 0
    while k < len(lines):
        if lines[k].startswith("ITEM: TIMESTEP"):
            step = int(lines[k + 1])
            n = int(lines[k + 3])
            at = k + 4
            while not lines[at].startswith("ITEM: ATOMS"):
                at += 1
            names = lines[at].split()[2:]
            table = np.loadtxt(lines[at + 1:at + 1 + n], ndmin=2)
            table = table[np.argsort(table[:, names.index("id")])]
            frames.append((step, {name: table[:, c] for c, name in enumerate(names)}))
            k = at + 1 + n
        else:
            k += 1
    return frames


def trajectory_dump(run_dir: Path) -> Path | None:
    """The scene's trajectory: the run folder's dump with the most frames that has id, radius and
    positions (the study's own final dump and one-frame snapshots excluded).

    Parameters
    ----------
    run_dir : pathlib.Path

    Returns
    -------
    pathlib.Path or None
    """
    best, most = None, 1
    for path in sorted(run_dir.glob("*.lammpstrj")):
        if path.name == FINAL_DUMP:
            continue
        text = path.read_text()
        header = text[:text.find("\n", text.find("ITEM: ATOMS"))]
        if not all(f" {c}" in header for c in ("id", "radius", "x", "y", "z")):
            continue
        count = text.count("ITEM: TIMESTEP")
        if count > most:
            best, most = path, count
    return best


def read_coupling_csv(path: Path) -> dict[str, np.ndarray]:
    """coupling.csv as column -> float array (empty cells NaN); {} if the run has none.

    Parameters
    ----------
    path : pathlib.Path

    Returns
    -------
    dict of str to ndarray
    """
    from coupler.coupling_csv import read_coupling_table   # its header carries units: "time [s]"

    return read_coupling_table(path) if path.exists() else {}


def read_run(run_dir: Path) -> RunData:
    """The final state, coupling.csv, summary.json and the trajectory's frames of one run.

    Parameters
    ----------
    run_dir : pathlib.Path

    Returns
    -------
    RunData
    """
    final = read_final(run_dir / FINAL_DUMP)
    coupling = read_coupling_csv(run_dir / "coupling.csv")
    summary = json.loads((run_dir / "summary.json").read_text())
    frames = []
    dump = trajectory_dump(run_dir)
    if dump is not None and "step" in coupling:
        # a frame is written at an accepted window's end: its step is one of coupling.csv's
        for step, cols in read_frames(dump):
            t = float(np.interp(step, coupling["step"], coupling["time"])) if step > 0 else 0.0
            frames.append((t, cols["id"].astype(np.int64), cols["radius"],
                           np.column_stack([cols["x"], cols["y"], cols["z"]])))
    return RunData(ids=final["id"].astype(np.int64), radius=final["radius"],
                   positions=np.column_stack([final["x"], final["y"], final["z"]]),
                   temperature=final.get("d_temperature"), coupling=coupling, summary=summary,
                   frames=frames)
