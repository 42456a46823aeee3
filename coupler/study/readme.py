"""The README's accuracy section, from results.csv rows alone: the table and the conclusion, whose
every number is a results.csv value and whose wording follows from those values.
"""
from __future__ import annotations

import math
import statistics
from pathlib import Path

from coupler.study.ladder import EVENT_SCENES, PAPER_WINDOW, SMALL
from coupler.study.measures import OBSERVABLE, OBSERVABLES
from coupler.study.orders import TARGETS
from coupler.study.report import BEGIN, END, FIGURE, Results, _e, format_table, read_csv, replace_section

P, CW = "paper", "conducting walls"
EV, EVC = EVENT_SCENES   # the paper's walls / conducting walls with a contact event
SCENE_LABELS = {P: "paper's walls", CW: "conducting walls", EV: "paper's walls with a contact event",
                EVC: "conducting walls with a contact event"}


def _tight(res: Results) -> float:
    return float(res.meta.get("tight_tol", 1e-8))


def _order_text(res: Results, kind: str, scene: str, observable: str) -> str:
    """An observed order with its rungs and R^2 (window order: fixed-point at the tight TOL)."""
    match = dict(scene=scene, coupling="fixed-point", tol=_tight(res), observable=observable)
    row = res.one(kind, **match)
    if row is None or not math.isfinite(row["value"]):
        return "-" if row is None else f"- ({int(row['points'])} resolved)"
    quality = f", R² {row['quality']:.2f}" if math.isfinite(row["quality"]) else ""
    return f"{row['value']:.2f} ({int(row['points'])} rungs{quality})"


def _rung_step(res: Results) -> float:
    return res.reference("paper")["step"]


def _short_setting(res: Results, row: dict) -> str:
    """A setting in a few words: coupling (TOL unless the tight one), window, and the step where it
    is not the rungs'."""
    tol = row["tol"]
    tol_text = f" TOL {tol:g}" if math.isfinite(tol) and tol != _tight(res) else ""
    step = row.get("step", math.nan)
    if not math.isfinite(step):
        step_text = ", the scene's step"
    elif step != _rung_step(res):
        step_text = f", step {step:.3g} s"
    else:
        step_text = ""
    return f"{row['coupling']}{tol_text}, {row['dt_max']:g} s{step_text}"


def _target_text(res: Results, scene: str, observable: str, target: float) -> str:
    row = res.one("target", scene=scene, observable=observable, target=target)
    if row is None:
        return "-"
    if row["note"] == "no measured setting":
        return "none measured"
    if row["note"] != "met":
        return "not certifiable"
    return f"{_short_setting(res, row)}: {row['relative_cost']:.2f}x"


def _names(names: list[str]) -> str:
    return ", ".join(OBSERVABLE[n].label for n in names)


def _ladder_tols(res: Results) -> list[float]:
    return sorted({r["tol"] for r in res.of("run") if r["role"] == "ladder" and math.isfinite(r["tol"])}, reverse=True)


def _time_text(res: Results) -> str:
    cpu = float(res.meta.get("cpu_seconds", "nan")) / 60
    reused = int(float(res.meta.get("reused", 0) or 0))
    if reused:
        return (f"{cpu:.1f} min CPU summed over the runs; {reused} of them were taken from an earlier pass "
                "(`--reuse`), so no wall time of the whole is measured")
    return f"{float(res.meta.get('study_seconds', 'nan')) / 60:.1f} min wall, {cpu:.1f} min CPU"


def _own(res: Results, scene: str, observable: str, role: str) -> float:
    return res.value("reference error", scene=scene, observable=observable, role=role)


def readme_section(res: Results, figure: str = f"runs/accuracy/{FIGURE}") -> str:
    """The README's accuracy section, from results.csv alone.

    Parameters
    ----------
    res : coupler.study.report.Results
    figure : str
        The figure's path as the README links it.

    Returns
    -------
    str
        Markdown, between the BEGIN and END markers.
    """
    tight = _tight(res)
    ref, check = res.reference("paper"), res.reference("paper", "check")
    default = res.default
    windows = res.meta.get("windows", "")
    couplings = sorted({r["coupling"] for r in res.of("run") if r["role"] == "ladder"})
    scenes = sorted({r["scene"] for r in res.of("run")}, key=list(SCENE_LABELS).index)
    lines = [BEGIN, "## What accuracy costs: `sinter study accuracy`", "",
             f"`sinter study accuracy [--quick] [--readme]` runs {int(float(res.meta.get('runs', 0)))} `sinter run`s "
             f"one after another ({_time_text(res)}, one core; `--quick`: two windows) of `{res.meta.get('script', '')}`: "
             "88 of the paper's particles pre-packed as an fcc lattice, pressed by the platen, with the current on, "
             f"for {float(res.meta.get('simulated_seconds', 'nan')):.2f} s: the bed heats, softens, compacts and bonds "
             f"without rearranging (`{res.meta.get('variables', '')}`; [docs/accuracy.md](docs/accuracy.md) says why "
             f"this scene). Ladders: window {windows} s x TOL {', '.join(f'{t:g}' for t in _ladder_tols(res))} x "
             f"{', '.join(couplings)}, and the mechanics step; scenes: {', '.join(SCENE_LABELS[s] for s in scenes)}. "
             f"Reference: fixed-point, TOL {tight:g}, window {ref['dt_max']:g} s, step {ref['step']:g} s (the rungs' "
             f"step); its own error is its difference from a check at half its window ({check['dt_max']:g} s, same step) "
             "plus the step's own error (the rungs' step halved at the paper's window). Errors are relative "
             "(curves: max over time; bonds: L1 in time; per atom: by atom id); cost: CPU time over the default's "
             f"(the paper's settings, fixed-point, TOL 5e-4, window 0.005 s, the scene's step: {default['cpu_seconds']:.1f} s). "
             "Every number is a row of `runs/accuracy/results.csv`.", "",
             f"![error against cost, one panel per observable]({figure})", "",
             "Paper's walls. Orders: fixed-point, TOL {:g}, rungs above the floor (rungs, R²). A target counts the "
             "reference's own error and is certifiable where it and the noise floor are at most {:.2g} of it.".format(
                 tight, SMALL), "",
             "| observable | reference's own error: window / step | window / smallest error | noise floor "
             "| default's error | order in the window | conducting walls | contact event: paper's / conducting walls "
             "| order in the step " + "".join(f"| {t:.1%} costs " for t in TARGETS) + "|",
             "|---" * (9 + len(TARGETS)) + "|"]
    for obs in OBSERVABLES:
        n = obs.name
        ratio = res.value("reference ratio", scene="paper", observable=n)
        lines.append(f"| {obs.label} | {_e(_own(res, 'paper', n, 'window'))} / {_e(_own(res, 'paper', n, 'step'))} "
                     f"| {ratio:.2g} " if math.isfinite(ratio) else
                     f"| {obs.label} | {_e(_own(res, 'paper', n, 'window'))} / {_e(_own(res, 'paper', n, 'step'))} | - ")
        lines[-1] += (f"| {_e(res.value('noise floor', scene='paper', observable=n))} "
                      f"| {_e(res.value('error', setting=default['setting'], observable=n))} "
                      f"| {_order_text(res, 'order', 'paper', n)} | {_order_text(res, 'order', CW, n)} "
                      f"| {_order_text(res, 'order', EV, n)} / {_order_text(res, 'order', EVC, n)} "
                      f"| {_order_text(res, 'step order', 'paper', n)} "
                      + "".join(f"| {_target_text(res, 'paper', n, t)} " for t in TARGETS) + "|")
    lines += ["", *conclusion(res), END]
    return "\n".join(lines) + "\n"


def conclusion(res: Results) -> list[str]:
    """What the numbers say, in short paragraphs whose every number is a results.csv value.

    Parameters
    ----------
    res : coupler.study.report.Results

    Returns
    -------
    list of str
        Markdown paragraphs.
    """
    return [p for part in (_reference(res), _orders(res), _noise(res), _settings(res), _pick(res))
            if part for p in (part, "")][:-1]


def _reference(res: Results) -> str:
    ratios = {o.name: res.value("reference ratio", scene="paper", observable=o.name) for o in OBSERVABLES}
    ratios = {n: q for n, q in ratios.items() if math.isfinite(q)}
    if not ratios:
        return ""
    small = [n for n, q in ratios.items() if q <= SMALL]
    large = [n for n, q in ratios.items() if q > SMALL]
    text = (f"**The reference** is separated from the ladder: its own error in the window is at most "
            f"{max(ratios.values()):.2g} of the smallest error the window ladders report "
            if not large else
            f"**The reference** is separated from the ladder in {len(small)} of {len(ratios)} observables (its own "
            f"error in the window at most {SMALL:.2g} of the smallest ladder error); not in the {_names(large)} "
            f"(ratio {_span([ratios[n] for n in large])}) ")
    text += "(paper's walls; conducting walls: at most " + _max_ratio(res, CW) + "). "
    for scene in (EV, EVC):
        rows = [r for r in res.of("reference ratio", scene=scene) if math.isfinite(r["value"])]
        worst = max(rows, key=lambda r: r["value"], default=None)
        if worst is not None and worst["value"] > SMALL:
            text += (f"With the {SCENE_LABELS[scene]} it is not: up to {worst['value']:.2g} "
                     f"({OBSERVABLE[worst['observable']].label}), a switch at a window's end is no smaller in a "
                     "finer run. ")
    steps = {o.name: (_own(res, "paper", o.name, "step"), _own(res, "paper", o.name, "window")) for o in OBSERVABLES}
    by_step = [n for n, (st, w) in steps.items() if math.isfinite(st) and math.isfinite(w) and st > w]
    if by_step:
        text += (f"The step's own error is the larger part in the {_names(by_step)}: it is common to every rung "
                 "(they run the reference's step), so it bounds the targets, not the orders. ")
    return text


def _span(values: list[float]) -> str:
    lo, hi = f"{min(values):.2g}", f"{max(values):.2g}"
    return lo if lo == hi else f"{lo} to {hi}"


def _factor(ratio: float) -> str:
    """How far apart two errors are, in words."""
    return "the same errors to 1%" if ratio < 1.01 else f"errors within a factor {ratio:.2g}"


def _max_ratio(res: Results, scene: str) -> str:
    values = [res.value("reference ratio", scene=scene, observable=o.name) for o in OBSERVABLES]
    values = [v for v in values if math.isfinite(v)]
    return f"{max(values):.2g}" if values else "-"


def _order_summary(res: Results, scene: str) -> tuple[str, float]:
    """One scene's window orders (fixed-point, tight TOL) in words, and their median (NaN: none)."""
    rows = [r for r in res.of("order", scene=scene, coupling="fixed-point", tol=_tight(res))
            if math.isfinite(r["value"]) and r["points"] >= 3]
    if not rows:
        return "no fit with three rungs", math.nan
    values = [r["value"] for r in rows]
    quality = [r["quality"] for r in rows if math.isfinite(r["quality"])]
    median = statistics.median(values)
    return (f"{min(values):.2f} to {max(values):.2f} (median {median:.2f}, median R² "
            f"{statistics.median(quality) if quality else math.nan:.2f})", median)


def _orders(res: Results) -> str:
    text = "**Orders in the window** (fixed-point, tight TOL): "
    parts, medians = [], {}
    for scene in (P, CW, EV, EVC):
        if res.one("run", scene=scene) is None:
            continue
        words, medians[scene] = _order_summary(res, scene)
        parts.append(f"{SCENE_LABELS[scene]} {words}")
    text += "; ".join(parts) + ". "
    text += ("Without the event no electrode contact opens or closes, so the paper's wall rule switches nothing and "
             "the errors are those of a smooth coupling. ")
    if math.isfinite(medians.get(EV, math.nan)):
        text += ("With it, the stagger sees the platen's contact at the end of the window in which it closed: the "
                 "current switches on, and with the paper's walls the top plane jumps to the wall temperature, up to "
                 "one window late; the error depends on where the contact time falls in a window (a sawtooth in the "
                 "window size, hence the low R²)")
        if math.isfinite(medians.get(EVC, math.nan)):
            text += (f"; with conducting walls only the current switches (median {medians[EVC]:.2f} against "
                     f"{medians[EV]:.2f})")
        text += ". "
    rows = [r["value"] for r in res.of("step order", scene="paper", coupling="fixed-point", tol=_tight(res))
            if math.isfinite(r["value"])]
    if rows:
        text += f"In the step (the paper's window): {min(rows):.2f} to {max(rows):.2f} (median {statistics.median(rows):.2f}). "
    return text


def _noise(res: Results) -> str:
    floors = [res.value("noise floor", scene="paper", observable=o.name) for o in OBSERVABLES]
    top = max((v for v in floors if math.isfinite(v)), default=math.nan)
    text = (f"**Noise.** A round-off change of the initial state (1e-14) changes no observable by more than "
            f"{top:.1e} (dashed line)")
    sens = res.one("sensitivity", scene="paper", observable="positions per atom")
    if sens is not None and math.isfinite(sens["value"]):
        size = float(sens["note"].split()[2])   # "relative change SIZE of VARIABLE"
        gain = sens["value"] / size
        text += (f"; a change of {size:g} moves the end positions by {sens['value']:.1e} radii ({gain:.2g} radii per "
                 "unit change): " + ("perturbations are not amplified, the scene is not chaotic" if gain < 1e3 else
                                     "perturbations are amplified: the scene is chaotic"))
    return text + ". "


def _settings(res: Results) -> str:
    """TOL, the step against the window, and the predictor, at the paper's window."""
    tight = _tight(res)
    parts = []
    spread = []
    for obs in OBSERVABLES:
        rows = [r for r in res.of("error", scene="paper", coupling="fixed-point", dt_max=PAPER_WINDOW, observable=obs.name)
                if r["role"] == "ladder" and math.isfinite(r["step"]) and math.isfinite(r["value"]) and r["value"] > 0]
        if len(rows) >= 2:
            rows.sort(key=lambda r: -r["tol"])
            spread.append(max(r["value"] for r in rows) / min(r["value"] for r in rows))
    if spread:
        parts.append(f"every TOL from {max(_ladder_tols(res)):g} to {min(_ladder_tols(res)):g} gives "
                     f"{_factor(max(spread))}: the window, not TOL, sets them")
    window = {r["observable"]: r["value"] for r in res.of("effect", scene="paper", role="window")}
    step = {r["observable"]: r["value"] for r in res.of("effect", scene="paper", role="step")}
    by_window = [n for n in window if n in step and window[n] > step[n]]
    if window and step:
        parts.append(f"halving the window changes more than halving the step in {len(by_window)} of {len(window)} "
                     "observables" + (f" (not in the {_names([n for n in window if n not in by_window])})"
                                      if len(by_window) < len(window) else ""))
    for name in sorted({r["coupling"] for r in res.of("run", scene="paper") if r["coupling"].startswith("predictor")
                        and r["role"] == "ladder"}):
        pairs = []
        for r in res.of("run", scene="paper", coupling=name, tol=tight):
            fixed = res.one("run", scene="paper", coupling="fixed-point", tol=tight, dt_max=r["dt_max"], step=r["step"])
            if r["role"] == "ladder" and fixed is not None:
                ratios = [res.value("error", setting=r["setting"], observable=o.name)
                          / res.value("error", setting=fixed["setting"], observable=o.name) for o in OBSERVABLES
                          if res.value("error", setting=fixed["setting"], observable=o.name) > 0]
                pairs.append((r["cpu_seconds"] / fixed["cpu_seconds"], r["iterations"] / fixed["iterations"],
                              max((max(q, 1 / q) for q in ratios if q > 0), default=math.nan)))
        if pairs:
            parts.append(f"`{name}` takes {_span([p[1] for p in pairs])}x fixed-point's iterations and "
                         f"{_span([p[0] for p in pairs])}x its CPU over the window ladder, {_factor(max(p[2] for p in pairs))}")
    return ("**At the paper's window:** " + "; ".join(parts) + ".") if parts else ""


def _pick(res: Results) -> str:
    text = "**What to pick.** "
    default = [r["value"] for r in res.of("error", setting=res.default["setting"]) if math.isfinite(r["value"]) and r["value"] > 0]
    if default:
        text += f"The default's errors range from {_e(min(default))} to {_e(max(default))}. "
    for target in TARGETS:
        rows = res.of("target", scene="paper", target=target)
        met = [r for r in rows if r["note"] == "met"]
        if met:
            worst = max(met, key=lambda r: r["relative_cost"])
            text += (f"{target:.1%}: certified in {len(met)} of {len(OBSERVABLES)} observables, the dearest "
                     f"({OBSERVABLE[worst['observable']].label}) {_short_setting(res, worst)}, "
                     f"{worst['relative_cost']:.2f}x the default. ")
        else:
            text += f"{target:.1%}: no measured setting. "
    return text


def regenerate(out_dir: Path, readme: Path | None = None, say=print) -> Results:
    """From out_dir/results.csv: the figure, the terminal table, and (if asked) the README section.

    Parameters
    ----------
    out_dir : pathlib.Path
        The study folder.
    readme : pathlib.Path, optional
        The README whose accuracy section is rewritten.
    say : callable
        Receives the tables.

    Returns
    -------
    Results
    """
    from coupler.study.figure import accuracy_figure

    res = Results(read_csv(out_dir / "results.csv"))
    accuracy_figure(out_dir / FIGURE, res)
    for scene in sorted({r["scene"] for r in res.of("run")}):
        say(format_table(res, scene))
    if readme is not None:
        figure = (out_dir / FIGURE).resolve()
        try:
            figure = figure.relative_to(readme.resolve().parent)
        except ValueError:
            pass
        readme.write_text(replace_section(readme.read_text(), readme_section(res, str(figure))))
        say(f"{readme}: accuracy section regenerated from {out_dir / 'results.csv'}")
    return res
