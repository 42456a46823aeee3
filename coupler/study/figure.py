"""The study's figure: error against cost, one panel per observable, from results.csv rows.

Every ladder run is a point (filled: the paper's walls, open: conducting walls; one colour and
marker per coupling); per scene and coupling, the window ladder at the tight TOL is a line (solid:
paper's walls, dotted: conducting walls), fixed-point at the paper's TOL a dashed one; the default
is a star; the step ladder (the paper's window, the step halved) is a grey line with crosses; the
contact-event scenes' window ladders are grey dash-dotted lines (filled: paper's walls, open:
conducting walls). Horizontal lines: the reference's own error (dotted) and the noise floor (dashed) of the
paper's scene (a floor far below every error is written in the panel instead). Errors of exactly
0 (bitwise equal runs) are drawn at PLOT_FLOOR.
"""
from __future__ import annotations

import math
from pathlib import Path

from coupler.study.ladder import PAPER_WINDOW as STEP_LADDER_WINDOW
from coupler.study.measures import OBSERVABLES

PLOT_FLOOR = 1e-16
COLOURS = ["#55a868", "#4c72b0", "#dd8452", "#c44e52", "#8172b3", "#937860"]
MARKERS = ["^", "o", "s", "D", "v", "P"]
EVENT_COLOUR = "#7f7f7f"


def accuracy_figure(path: Path, res) -> Path:
    """Draw the figure from a report.Results; returns the path written.

    Parameters
    ----------
    path : pathlib.Path
        The PNG to write.
    res : coupler.study.report.Results

    Returns
    -------
    pathlib.Path
    """
    from matplotlib import ticker

    from coupler import plots

    tight = float(res.meta.get("tight_tol", 1e-8))
    paper_tol = float(res.meta.get("paper_tol", 5e-4))
    couplings = []
    for r in res.of("run"):
        if r["role"] == "ladder" and r["coupling"] not in couplings:
            couplings.append(r["coupling"])
    style = {c: dict(color=COLOURS[k % len(COLOURS)], marker=MARKERS[k % len(MARKERS)]) for k, c in enumerate(couplings)}
    ncol = 3
    nrow = math.ceil(len(OBSERVABLES) / ncol)
    fig, axes = plots.plt.subplots(nrow, ncol, figsize=(15, 4.0 * nrow + 1.2), squeeze=False)
    for ax, obs in zip(axes.flat, OBSERVABLES):
        errors = res.of("error", observable=obs.name)
        shown = []
        for scene, fill in (("paper", True), ("conducting walls", False)):
            where = "" if scene == "paper" else ", conducting walls"
            for coupling in couplings:
                pts = [r for r in errors if r["scene"] == scene and r["coupling"] == coupling and r["role"] == "ladder"]
                if not pts:
                    continue
                colour = style[coupling]["color"]
                ax.scatter([r["cpu_seconds"] for r in pts], [_y(r["value"]) for r in pts], s=26, zorder=5,
                           marker=style[coupling]["marker"], facecolor=colour if fill else "white", edgecolor=colour,
                           label=f"{coupling}, every run{where}")
                shown += [r["value"] for r in pts]
                # the window ladder at the tight TOL (loose: its only TOL), coarsest window first
                for tol, dashes in ((tight, "-" if fill else ":"), (paper_tol, "--")):
                    line = sorted([r for r in pts if (math.isnan(r["tol"]) or r["tol"] == tol) and not r["default"]],
                                  key=lambda r: -r["dt_max"])
                    if len({r["dt_max"] for r in line}) < 2 or (dashes == "--" and (coupling != "fixed-point" or not fill)):
                        continue
                    tol_text = "" if math.isnan(line[0]["tol"]) else f" TOL {tol:g}"
                    ax.plot([r["cpu_seconds"] for r in line], [_y(r["value"]) for r in line], ls=dashes, lw=1.1,
                            color=colour, zorder=4, label=f"{coupling}{tol_text}: window {line[0]['dt_max']:g} to "
                            f"{line[-1]['dt_max']:g} s{where}")
            # the step ladder at the paper's window (fixed-point, tight TOL), coarsest step first
            line = sorted([r for r in errors if r["scene"] == scene and (r["role"] == "step" or (
                r["role"] == "ladder" and r["coupling"] == "fixed-point" and r["tol"] == tight
                and r["dt_max"] == STEP_LADDER_WINDOW and math.isfinite(r["step"])))], key=lambda r: -r["step"])
            if len(line) >= 2:
                ax.plot([r["cpu_seconds"] for r in line], [_y(r["value"]) for r in line], ls="-" if fill else ":",
                        lw=1.6, color="black", alpha=0.45, marker="x", zorder=4,
                        label=f"fixed-point TOL {tight:g}, window {STEP_LADDER_WINDOW:g} s: step {line[0]['step']:.3g} "
                        f"to {line[-1]['step']:.3g} s{where}")
                shown += [r["value"] for r in line]
        # the contact-event scenes: fixed-point's window ladder at the tight TOL (dash-dotted)
        for scene, fill in (("paper, contact event", True), ("conducting walls, contact event", False)):
            line = sorted([r for r in errors if r["scene"] == scene and r["role"] == "ladder"
                           and r["coupling"] == "fixed-point" and r["tol"] == tight], key=lambda r: -r["dt_max"])
            if len(line) >= 2:
                ax.plot([r["cpu_seconds"] for r in line], [_y(r["value"]) for r in line], ls="-.", lw=1.1,
                        color=EVENT_COLOUR, marker="o", mfc=EVENT_COLOUR if fill else "white", mec=EVENT_COLOUR,
                        zorder=4, label=f"fixed-point TOL {tight:g}: window {line[0]['dt_max']:g} to "
                        f"{line[-1]['dt_max']:g} s, {scene}")
                shown += [r["value"] for r in line]
        default = [r for r in errors if r["default"]]
        if default:
            ax.scatter([default[0]["cpu_seconds"]], [_y(default[0]["value"])], marker="*", s=260, facecolor="none",
                       edgecolor="black", lw=1.3, zorder=7, label="default: fixed-point, TOL 5e-4, window 0.005 s, the scene's step")
        resolved = [v for v in shown if math.isfinite(v) and v > 0]
        bottom = min(resolved) / 30 if resolved else PLOT_FLOOR
        # a floor within 1e3 of the errors is drawn; one far below them (round-off, 1e-14) is written
        # in the panel: drawn, it would squash the errors into the top of the panel
        floor = res.value("noise floor", scene="paper", observable=obs.name)
        if math.isfinite(floor) and floor > 0 and resolved and floor >= min(resolved) / 1e3:
            bottom = min(bottom, floor / 3)
        for kind, ls, label in (("reference error", ":", "reference's own error in the window (paper's walls)"),
                                ("noise floor", "--", "noise floor (paper's walls)")):
            value = res.value(kind, scene="paper", observable=obs.name)
            if not math.isfinite(value):
                continue
            if value >= bottom:
                ax.axhline(value, color="grey", ls=ls, lw=1.0, label=label)
            else:   # far below the errors, or 0 (bitwise equal runs)
                ax.text(0.02, 0.03 if kind == "noise floor" else 0.09, f"{label}: {value:.0e}",
                        transform=ax.transAxes, fontsize=7, color="grey")
        ax.set_ylim(bottom=bottom)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_major_locator(ticker.LogLocator(base=10.0, subs=(1.0, 1.5, 2.0, 3.0, 5.0, 7.0)))
        ax.xaxis.set_major_formatter(ticker.FormatStrFormatter("%g"))
        ax.xaxis.set_minor_formatter(ticker.NullFormatter())
        ax.set_title(obs.label, fontsize=10)
        ax.set_xlabel("cost of the run: CPU s (= wall s on an idle core)", fontsize=8)
        ax.set_ylabel("relative error", fontsize=8)
        ax.grid(True, which="both", alpha=0.25)
    for ax in list(axes.flat)[len(OBSERVABLES):]:
        ax.axis("off")
    unique = {}
    for ax in axes.flat:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            unique.setdefault(label, handle)
    fig.legend(unique.values(), unique.keys(), loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle(f"accuracy against cost: {res.meta.get('script', '')} {res.meta.get('variables', '')}", fontsize=10)
    fig.tight_layout(rect=(0, 0.13, 1, 0.97))
    return plots.save(fig, path)


def _y(value: float) -> float:
    return PLOT_FLOOR if not math.isfinite(value) or value < PLOT_FLOOR else value
