"""The accuracy study: run the ladder, measure every run against the reference, and turn the
measurements into results.csv rows (every number the README shows is one of them).
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

import coupler.study.orders as orders
from coupler.study.ladder import (COUPLING, COUPLINGS, DEFAULT_SCRIPT, PAPER_DEFAULTS, PAPER_TOL, PAPER_WINDOW,
                                  QUICK_SCENE_VARIABLES, SCENE_VARIABLES, SCENES, SETTING_VARIABLES, SMALL,
                                  ROUND_OFF_ERROR, STEP_VARIABLE, TIGHT_TOL, StepScale, StudyInputError, build_ladder, noise_base)
from coupler.study.measures import OBSERVABLES, errors
from coupler.study.runs import has_temperature, index_value, read_run, reads_variable, run_setting


def scene_variables(script: Path, variables, quick: bool) -> list[list[str]]:
    """The reduced scene's ``-var`` list for the default script (none for a user's), then the
    user's own ``-var`` (they win), then the paper's settings of the variables the script reads and
    nobody set (PAPER_DEFAULTS: the study's default row is the paper's Algorithm 1 whatever the
    scene's own default is).

    Parameters
    ----------
    script : pathlib.Path
        The LAMMPS input script.
    variables : list of list of str
        ``-var`` NAME VALUE... lists.
    quick : bool
        The ``--quick`` scene.

    Returns
    -------
    list of list of str
    """
    base = [list(v) for v in (QUICK_SCENE_VARIABLES if quick else SCENE_VARIABLES)] if script == DEFAULT_SCRIPT else []
    given = {v[0] for v in variables}
    chosen = [v for v in base if v[0] not in given] + [list(v) for v in variables]
    named = {v[0] for v in chosen}
    return chosen + [list(v) for v in PAPER_DEFAULTS if v[0] not in named and reads_variable(script, chosen, v[0])]


def run_ladder(script: Path, out_dir: Path, base, quick: bool, say=print, couplings=None, reuse: bool = False):
    """Every run of the ladder, serially (each wall time measured alone).

    Parameters
    ----------
    script : pathlib.Path
        The LAMMPS input script.
    out_dir : pathlib.Path
        The study folder (one run folder per setting).
    base : list of list of str
        The scene's ``-var`` list (:func:`scene_variables`).
    quick : bool
        The small ladder.
    say : callable
        Progress lines.
    couplings : list of str, optional
        The coupling axis; None: all the script offers.
    reuse : bool
        Take finished runs of an earlier study in ``out_dir`` that ran with the same settings.

    Returns
    -------
    (Ladder, dict name -> summary, dict name -> RunData)
    """
    for name in SETTING_VARIABLES:
        if not reads_variable(script, base, name):
            raise StudyInputError(f"{script}: the script never reads the variable {name} (-var {name} sets the "
                             "coupling; see lammps_inputs/zohdi2014_stagger.in)")
    offered = [c.name for c in COUPLINGS if (couplings is None or c.name in couplings)
               and all(reads_variable(script, base, v) for v, _ in c.variables)]
    for c in COUPLINGS:
        if c.name not in offered and (couplings is None or c.name in couplings):
            say(f"  coupling {c.name}: left out, the script does not read "
                + ", ".join(v for v, _ in c.variables if not reads_variable(script, base, v)))
    own_steps = index_value(script, base, STEP_VARIABLE)
    try:
        steps = own_steps is not None and float(own_steps) > 0
    except ValueError:
        steps = False
    if not steps:
        say(f"  mechanics step: the script has no numeric index variable {STEP_VARIABLE}; every run keeps "
            "the script's step (no step ladder; windows are not whole numbers of steps)")
    scenes = [name for name, extra in SCENES.items() if all(reads_variable(script, base, v[0]) for v in extra)]
    for name in SCENES:
        if name not in scenes:
            say(f"  scene {name}: left out, the script does not read "
                + ", ".join(v[0] for v in SCENES[name] if not reads_variable(script, base, v[0])))
    ladder = build_ladder(quick, offered, steps, scenes)
    ladder.left_out = [c.name for c in COUPLINGS if c.name not in offered and (couplings is None or c.name in couplings)]
    out_dir.mkdir(parents=True, exist_ok=True)   # only once the script is known to fit
    temperature = has_temperature(script, base)
    summaries, data = {}, {}
    needed = {noise_base(s).name for s in ladder.settings if s.perturbation is not None}
    scale = None
    for k, setting in enumerate(list(ladder.settings)):
        try:
            summary = run_setting(setting, script, base, out_dir, temperature, scale, reuse)
        except RuntimeError as err:
            # a ladder run that fails (e.g. no convergence at dt_min) is a result, not the end of the
            # study; the references, the default and the noise runs' bases must run
            if setting.role != "ladder" or setting.is_default or setting.name in needed:
                raise
            say(f"  [{k + 1}/{len(ladder.settings)}] {setting.name}: FAILED, {str(err).splitlines()[0]}")
            ladder.settings.remove(setting)
            ladder.failed.append((setting, str(err).splitlines()[0]))
            continue
        if setting.is_default and steps:
            # the default keeps the script's step: from it, the steps_per_contact of every other step
            scale = StepScale(float(own_steps), summary["script_step"])
            if not math.isfinite(scale.step):
                raise StudyInputError(f"{script}: log.lammps shows no timestep before the first run")
        elif setting.step is not None and not math.isclose(summary["script_step"], setting.step, rel_tol=1e-9):
            raise StudyInputError(f"{script}: -var {STEP_VARIABLE} {scale.value_for(setting.step)} gave the step "
                                  f"{summary['script_step']:g} s, not {setting.step:g} s: the script's step is not "
                                  f"proportional to 1/{STEP_VARIABLE}")
        summaries[setting.name] = summary
        data[setting.name] = read_run(summary["run_dir"])
        summary["simulated_seconds"] = float(data[setting.name].coupling["time"][-1])
        say(f"  [{k + 1}/{len(ladder.settings)}] {setting.name}: {summary['cpu_seconds']:.1f} s CPU ({summary['wall_seconds']:.1f} s wall), "
            f"{summary.get('coupling_steps')} windows, {summary.get('iterations')} iterations, "
            f"{summary.get('rejections')} rejections" + (" (reused)" if summary.get("reused") else ""))
    return ladder, summaries, data


def _cost(summary: dict, default_cpu: float) -> dict:
    """A run's cost. The measure is the CPU time of its process (its wall time on an idle core: the
    study runs serially, one core); the wall time is kept too (it is inflated on a shared machine)."""
    cpu = float(summary["cpu_seconds"])
    residual = summary.get("energy_residual")
    steps, end = summary.get("lammps_steps"), summary.get("simulated_seconds")
    return {"wall_seconds": float(summary["wall_seconds"]), "cpu_seconds": cpu, "relative_cost": cpu / default_cpu,
            "mechanics_step": end / steps if steps and end else math.nan,
            "lammps_steps": summary.get("lammps_steps"), "coupling_steps": summary.get("coupling_steps"),
            "iterations": summary.get("iterations"), "rejections": summary.get("rejections"),
            "energy_residual": math.nan if residual is None else float(residual)}


def results(ladder, summaries: dict, data: dict) -> list[dict]:
    """results.csv rows (kinds: run, failed, error, reference error, reference ratio, noise, noise
    floor, sensitivity, order, order step, step order, effect, target; see coupler/study/__init__.py).

    Parameters
    ----------
    ladder : coupler.study.ladder.Ladder
    summaries : dict
        Setting name -> summary.json.
    data : dict
        Setting name -> coupler.study.runs.RunData.

    Returns
    -------
    list of dict
    """
    default = next(s for s in ladder.settings if s.is_default)
    default_cpu = float(summaries[default.name]["cpu_seconds"])
    rows = []

    def describe(s) -> dict:
        return {"scene": s.scene, "setting": s.name, "role": s.role, "coupling": s.coupling,
                "tol": s.tol if COUPLING[s.coupling].uses_tol else math.nan, "dt_max": s.dt_max,
                "step": math.nan if s.step is None else s.step, "default": s.is_default}

    for s in ladder.settings:
        rows.append({"kind": "run", **describe(s), **_cost(summaries[s.name], default_cpu)})
    for s, why in ladder.failed:
        rows.append({"kind": "failed", **describe(s), "note": why})
    floors, ref_errors, ref_totals = {}, {}, {}
    effects = _effects(ladder, data)
    for scene in ladder.scenes:
        ref, check = ladder.references(scene)
        # the reference's own error in the window: the reference against its check (half its window,
        # the same step); in the step: halving the rungs' step at the paper's window (the step
        # ladder's finest pair; a bound on the step's error for an order >= 1, Richardson: the error
        # at the step s is d / (2^p - 1) <= d). The window ladder's rungs share the reference's step,
        # so only the window part is under their errors; a target (error against the converged
        # answer) counts both.
        self_error = errors(data[ref.name], data[check.name])
        step_error = {r["observable"]: r["value"] for r in effects if r["scene"] == scene and r["role"] == "step"}
        for obs in OBSERVABLES:
            window, step = self_error[obs.name], step_error.get(obs.name, math.nan)
            ref_errors[scene, obs.name] = window
            ref_totals[scene, obs.name] = _finite(window) + _finite(step)
            for role, value, note in (("window", window, f"against {check.name}"),
                                      ("step", step, "halving the rungs' step at the paper's window"),
                                      ("total", ref_totals[scene, obs.name], "window + step")):
                rows.append({"kind": "reference error", **describe(ref), "role": role, "observable": obs.name,
                             "value": value, "note": note})
        rows += _divergence(scene, data[ref.name], data[check.name], f"{ref.name} against {check.name}")
        noise = [s for s in ladder.settings if s.scene == scene and s.role in ("noise", "sensitivity")]
        floor = {o.name: 0.0 for o in OBSERVABLES}
        for s in noise:
            e = errors(data[s.name], data[noise_base(s).name])
            for obs in OBSERVABLES:
                rows.append({"kind": s.role, **describe(s), "observable": obs.name, "value": e[obs.name],
                             "note": f"relative change {s.perturbation.size:g} of {s.perturbation.variable}"})
                if s.role == "noise" and math.isfinite(e[obs.name]):
                    floor[obs.name] = max(floor[obs.name], e[obs.name])
        for obs in OBSERVABLES:
            floors[scene, obs.name] = floor[obs.name]
            rows.append({"kind": "noise floor", "scene": scene, "observable": obs.name, "value": floor[obs.name],
                         "note": "largest change over the round-off perturbed runs"})
    measured_runs = [s for s in ladder.settings if s.role in ("ladder", "step")]
    ref_of = {scene: ladder.references(scene)[0].name for scene in ladder.scenes}
    measured = {}
    for s in measured_runs:
        measured[s.name] = errors(data[s.name], data[ref_of[s.scene]])
        cost = _cost(summaries[s.name], default_cpu)
        for obs in OBSERVABLES:
            rows.append({"kind": "error", **describe(s), "observable": obs.name, "value": measured[s.name][obs.name],
                         "cpu_seconds": cost["cpu_seconds"], "relative_cost": cost["relative_cost"]})
    # the reference's own error (in the window) against the smallest error of the window ladders (what
    # "small" is measured by: the rungs share the reference's step)
    for scene in ladder.scenes:
        for obs in OBSERVABLES:
            # errors at round-off are not errors of the settings (the paper's walls' Joule energy: 4e-15)
            errs = [measured[s.name][obs.name] for s in measured_runs if s.scene == scene and s.role == "ladder"
                    and s.step is not None
                    and math.isfinite(measured[s.name][obs.name]) and measured[s.name][obs.name] > ROUND_OFF_ERROR]
            smallest = min(errs) if errs else math.nan
            ratio = ref_errors[scene, obs.name] / smallest if errs else math.nan
            rows.append({"kind": "reference ratio", "scene": scene, "observable": obs.name, "value": ratio,
                         "quality": smallest, "note": f"reference's own error / smallest error (quality); small: <= {SMALL:.2g}"})
    rows += _orders(ladder, measured, floors, ref_errors, data)
    rows += effects
    # what a target costs: the cheapest measured run of each scene meeting it
    for scene in ladder.scenes:
        for obs in OBSERVABLES:
            candidates = [{"setting": s.name, "coupling": s.coupling, "tol": s.tol, "dt_max": s.dt_max,
                           "step": math.nan if s.step is None else s.step, "role": s.role,
                           "value": measured[s.name][obs.name], "cpu_seconds": summaries[s.name]["cpu_seconds"]}
                          for s in measured_runs if s.scene == scene]
            for target in orders.TARGETS:
                best = orders.cheapest(candidates, target, ref_totals[scene, obs.name], floors[scene, obs.name], SMALL)
                row = {"kind": "target", "scene": scene, "observable": obs.name, "target": target,
                       "note": best["note"]}
                if best["note"] == "met":
                    row.update(setting=best["setting"], coupling=best["coupling"], dt_max=best["dt_max"],
                               step=best["step"], role=best["role"],
                               tol=best["tol"] if COUPLING[best["coupling"]].uses_tol else math.nan,
                               value=best["value"], cpu_seconds=best["cpu_seconds"],
                               relative_cost=best["cpu_seconds"] / default_cpu)
                rows.append(row)
    return rows


def _divergence(scene: str, run, ref, note: str) -> list[dict]:
    """How the reference and its check part over time: RMS distance of the same atoms (over the mean
    radius) at every trajectory frame both runs wrote at the same time."""
    rows = []
    frames = {round(t, 9): (ids, x) for t, ids, _, x in ref.frames}
    scale = float(np.mean(ref.radius))
    for t, ids, _, x in run.frames:
        other = frames.get(round(t, 9))
        if other is None or not np.array_equal(ids, other[0]):
            continue
        d = np.linalg.norm(x - other[1], axis=1)
        rows.append({"kind": "divergence", "scene": scene, "observable": "positions per atom", "time": t,
                     "value": float(np.sqrt(np.mean(d ** 2)) / scale), "note": note})
    return rows


def _orders(ladder, measured: dict, floors: dict, ref_errors: dict, data: dict) -> list[dict]:
    """Observed orders. In the window size: one window ladder per scene, coupling, TOL and step (the
    step fixed), its errors against the reference (which runs the same step), the rungs above the
    floor (the largest of the noise floor, the reference's own error in the window and round-off,
    ROUND_OFF_ERROR). In the mechanics step: the step ladder of each scene at the paper's window
    (fixed-point, tight TOL), each run against the run of the finest step at that window (the same
    window: the step's effect alone), the runs above the noise floor and round-off."""
    rows = []
    groups = {}
    for s in ladder.settings:
        if s.role == "ladder":
            groups.setdefault(("order", s.scene, s.coupling, s.tol, s.step), []).append(s)
    for s in ladder.settings:
        if s.role == "step" or (s.role == "ladder" and s.coupling == "fixed-point" and s.tol == TIGHT_TOL
                                and s.dt_max == PAPER_WINDOW and s.step is not None):
            groups.setdefault(("step order", s.scene, s.coupling, s.tol, s.dt_max), []).append(s)
    for (kind, scene, coupling, tol, fixed), members in groups.items():
        axis = (lambda s: s.dt_max) if kind == "order" else (lambda s: s.step)
        if len({axis(s) for s in members}) < 2:
            continue
        if kind == "step order":
            finest = min(members, key=lambda s: s.step)
            members = [s for s in members if s is not finest]
            errs = {s.name: errors(data[s.name], data[finest.name]) for s in members}
        else:
            errs = {s.name: measured[s.name] for s in members}
        for obs in OBSERVABLES:
            # round-off differences are no rungs (the bonds of two steps: the same formation windows,
            # whose end times differ in the last digits)
            floor = max(floors[scene, obs.name], ROUND_OFF_ERROR)
            if kind == "order":
                floor = max(floor, _finite(ref_errors[scene, obs.name]))
            fit = orders.fit_order([axis(s) for s in members], [errs[s.name][obs.name] for s in members], floor)
            base = {"scene": scene, "coupling": coupling, "tol": tol if COUPLING[coupling].uses_tol else math.nan,
                    "observable": obs.name}
            if kind == "order":
                base["step"] = math.nan if fixed is None else fixed
                note = f"rungs above the floor {floor:.1e}"
            else:
                base["dt_max"] = fixed
                note = f"against step {finest.step:g} s at the same window; above the noise floor {floor:.1e}"
            rows.append({"kind": kind, **base, "value": fit["order"], "quality": fit["quality"],
                         "points": fit["points"], "note": note})
            if kind == "order":
                for coarse, fine, p in fit["steps"]:
                    rows.append({"kind": "order step", **base, "dt_max": fine, "value": p,
                                 "note": f"from windows {coarse:g} and {fine:g} s"})
    return rows


def _effects(ladder, data: dict) -> list[dict]:
    """Which discretisation dominates, per scene and observable, at the paper's window (fixed-point,
    tight TOL): ``window``: halving the window at the rungs' step (the run at half the paper's
    window against the run at the paper's window, both at the rungs' step); ``step``: halving the
    step at the paper's window (the step ladder's finest step against its double). Same-window runs
    compared on purpose: this isolates the step, it is no error against the reference."""
    rows = []
    for scene in ladder.scenes:
        at = {(s.dt_max, s.step): s for s in ladder.settings if s.scene == scene and s.coupling == "fixed-point"
              and s.tol == TIGHT_TOL and s.role in ("ladder", "step")}
        steps = sorted({h for w, h in at if w == PAPER_WINDOW and h is not None})
        rung = ladder.references(scene)[0].step   # the rungs' step is the reference's
        pairs = []
        if (PAPER_WINDOW, rung) in at and (PAPER_WINDOW / 2, rung) in at:
            pairs.append(("window", at[PAPER_WINDOW, rung], at[PAPER_WINDOW / 2, rung]))
        if len(steps) >= 2:
            pairs.append(("step", at[PAPER_WINDOW, steps[1]], at[PAPER_WINDOW, steps[0]]))
        for what, coarse, fine in pairs:
            e = errors(data[coarse.name], data[fine.name])
            for obs in OBSERVABLES:
                rows.append({"kind": "effect", "scene": scene, "setting": coarse.name, "coupling": "fixed-point",
                             "tol": TIGHT_TOL, "dt_max": coarse.dt_max, "step": coarse.step, "observable": obs.name,
                             "value": e[obs.name], "role": what, "note": f"{coarse.name} against {fine.name}"})
    return rows


def _finite(value) -> float:
    return float(value) if value is not None and math.isfinite(value) else 0.0


def study(script: Path, out_dir: Path, variables, quick: bool = False, say=print, couplings=None,
          readme: Path | None = None, reuse: bool = False) -> list[dict]:
    """Run the study; write results.csv, accuracy.png (and the README section if asked).

    Parameters
    ----------
    script : Path
        The scene (default: lammps_inputs/in.study_bed, docs/accuracy.md).
    out_dir : Path
        Where results.csv, accuracy.png and runs/ go.
    variables : list of [name, value]
        The user's ``-var`` settings of the scene.
    quick : bool
        The small ladder of ``--quick``.
    readme : Path, optional
        A README whose accuracy section (between the markers) is regenerated from results.csv.
    reuse : bool
        Take finished runs of an earlier study in ``out_dir`` that ran with the same settings (their
        recorded cost; the study's own wall time then counts only what ran now).

    Returns
    -------
    list of dict
        The results.csv rows.
    """
    import coupler.study.readme as readme_module
    import coupler.study.report as report

    base = scene_variables(script, variables, quick)
    start = time.perf_counter()
    say(f"sinter study accuracy: {script}, serial, " + " ".join("-var " + " ".join(v) for v in base))
    ladder, summaries, data = run_ladder(script, out_dir, base, quick, say, couplings, reuse)
    rows = results(ladder, summaries, data)
    elapsed = time.perf_counter() - start
    meta = {"script": script.name if script == DEFAULT_SCRIPT else str(script),
            "variables": " ".join(f"{v[0]}={' '.join(v[1:])}" for v in base), "quick": quick,
            "study_seconds": f"{elapsed:.0f}", "runs": len(ladder.settings),
            "cpu_seconds": f"{sum(float(s.get('cpu_seconds', 0.0)) for s in summaries.values()):.0f}", "tight_tol": TIGHT_TOL,
            "paper_tol": PAPER_TOL, "windows": " ".join(f"{h:g}" for h in ladder.windows),
            "left_out": " ".join(ladder.left_out),
            "reused": sum(bool(s.get("reused")) for s in summaries.values()),
            "simulated_seconds": f"{float(data[ladder.references('paper')[0].name].coupling['time'][-1]):.4g}",
            "phases": " ".join(f"{p['name']}:{float(p['time']):.4g}" for p in
                               data[ladder.references('paper')[0].name].summary.get("phases", []))}
    rows.insert(0, {"kind": "study", "value": elapsed, "wall_seconds": elapsed,
                    "note": "; ".join(f"{k}={v}" for k, v in meta.items())})
    report.write_csv(out_dir / "results.csv", rows)
    readme_module.regenerate(out_dir, readme, say=say)
    say(f"study: {elapsed:.0f} s wall in all, {len(ladder.settings)} runs; {out_dir / 'results.csv'}")
    return rows
