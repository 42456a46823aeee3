"""The observables of the accuracy study and the error of one run against another.

Every error is relative (dimensionless), so that one target (10%, 1%, 0.1%) applies to all:

=================  ===========================================================================
observable         error of a run against the reference
=================  ===========================================================================
densification      bulk volume fraction against time (coupling.csv ``volume_fraction``, the
                   paper's measure, overlaps counted twice): max_t |phi - phi_ref| / max_t phi_ref
solid fraction     union volume of the spheres over the same bed volume, against time: same norm
theta mean         mean temperature against time (coupling.csv ``theta_mean``): same norm
theta max          largest temperature against time (``theta_max``): same norm
end density        end relative density (solid fraction of the final state): |d - d_ref| / d_ref
joule energy       total Joule heat delivered (J): |E - E_ref| / E_ref
bonds              number of bonds against time (coupling.csv ``bonds``), an integer count, so in
                   the L1 norm: int |n - n_ref| dt / int n_ref dt (a bond that forms a time d
                   late adds d / int n_ref dt: first order in the window where max |n - n_ref|
                   would stay O(1) as long as any bond is late); without the column, the count
                   at the end, |n - n_ref| / n_ref
theta per atom     final temperature by atom id: ||theta - theta_ref||_2 / ||theta_ref||_2
positions per atom final positions by atom id: RMS |r - r_ref| over the mean particle radius
=================  ===========================================================================

Curves: the run's curve is interpolated linearly at the reference's times inside both runs' spans
(the windows of two runs end at different times).

The solid fraction. coupling.csv's ``solid_fraction`` column is used when the run has one;
otherwise it is computed here from the trajectory dump's frames (and, at the end, the final dump):
solid fraction = bulk fraction x (union volume / sum of sphere volumes), the union by
inclusion-exclusion to second order (every overlapping pair's lens subtracted exactly; a point
inside three spheres is subtracted once too often, so the union is a lower bound when triple
overlaps exist), the bed volume that of ``sinter/measure``. Lenses of pairs cut by the bed's top
count as a whole. The frames print 6 digits (positions to ~1e-6 m): errors below ~1e-5 of this
curve are not resolved (the noise floor shows it).

Joule energy: summary.json's ``joule_energy`` when present; otherwise ``heat_in`` (the trapezoid of
the heat delivered over the accepted windows), which is the Joule energy alone where the walls fix
the particles' temperature (their heat is not metered) and Joule + wall heat with conducting walls.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from coupler.packing import lens_volume
from coupler.study.runs import RunData


@dataclass(frozen=True)
class Observable:
    """One observable: its results.csv name, a label, and its kind (curve | scalar | field).

    Parameters
    ----------
    name : str
    label : str
    kind : {"curve", "scalar", "field"}
    """

    name: str
    label: str
    kind: str


OBSERVABLES = [
    Observable("densification", "densification curve (bulk fraction)", "curve"),
    Observable("solid fraction", "solid fraction curve", "curve"),
    Observable("theta mean", "mean temperature curve", "curve"),
    Observable("theta max", "max temperature curve", "curve"),
    Observable("end density", "end relative density", "scalar"),
    Observable("joule energy", "total Joule energy", "scalar"),
    Observable("bonds", "number of bonds (L1 in time)", "curve"),
    Observable("theta per atom", "temperature per atom (L2)", "field"),
    Observable("positions per atom", "positions per atom (RMS / R)", "field"),
]
OBSERVABLE = {o.name: o for o in OBSERVABLES}


def lens_volumes(positions: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Volume (m^3) of every overlapping pair's lens, for spheres of the given centres and radii.

    Two spheres r1, r2 at distance d < r1 + r2 share
    V = pi (r1 + r2 - d)^2 (d^2 + 2 d (r1 + r2) - 3 (r1 - r2)^2) / (12 d);
    for d <= |r1 - r2| the smaller sphere lies inside the other and V is its volume.

    Parameters
    ----------
    positions : ndarray
        (n, 3) centres (m).
    radius : ndarray
        (n,) radii (m).

    Returns
    -------
    ndarray
        One lens volume (m^3) per overlapping pair.
    """
    from scipy.spatial import cKDTree

    if len(radius) < 2:
        return np.zeros(0)
    pairs = cKDTree(positions).query_pairs(2.0 * float(radius.max()), output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros(0)
    r1, r2 = radius[pairs[:, 0]], radius[pairs[:, 1]]
    d = np.linalg.norm(positions[pairs[:, 0]] - positions[pairs[:, 1]], axis=1)
    touching = d < r1 + r2
    # the same lens as the solid fraction of coupling.csv (one formula for both)
    return lens_volume(r1[touching], r2[touching], d[touching])


def union_ratio(positions: np.ndarray, radius: np.ndarray) -> float:
    """Union volume of the spheres over the sum of their volumes (pair inclusion-exclusion).

    Parameters
    ----------
    positions : ndarray
        (n, 3) centres (m).
    radius : ndarray
        (n,) radii (m).

    Returns
    -------
    float
        Dimensionless; NaN without volume.
    """
    total = float(np.sum(4.0 / 3.0 * np.pi * radius ** 3))
    return 1.0 - float(np.sum(lens_volumes(positions, radius))) / total if total > 0 else math.nan


def solid_fraction_curve(run: RunData) -> tuple[np.ndarray, np.ndarray] | None:
    """(time s, solid fraction): coupling.csv's column if the run has one, else from the frames and
    the final state (see the module docstring).

    Parameters
    ----------
    run : coupler.study.runs.RunData

    Returns
    -------
    (ndarray, ndarray) or None
        Times (s) and solid fractions (dimensionless); None without the data.
    """
    c = run.coupling
    if "solid_fraction" in c and np.isfinite(c["solid_fraction"]).any():
        return c["time"], c["solid_fraction"]
    if "volume_fraction" not in c or not len(run.frames):
        return None
    times = [t for t, *_ in run.frames] + [float(c["time"][-1])]
    ratios = [union_ratio(x, r) for _, _, r, x in run.frames] + [union_ratio(run.positions, run.radius)]
    times, ratios = np.array(times), np.array(ratios)
    keep = np.concatenate([np.diff(times) > 0, [True]])   # a frame at the last window: the final dump wins
    times, ratios = times[keep], ratios[keep]
    return times, np.interp(times, c["time"], c["volume_fraction"]) * ratios


def curve_error(time, values, ref_time, ref_values) -> float:
    """max |values(t) - ref(t)| / max |ref| over the reference's times inside both spans.

    Parameters
    ----------
    time, values : ndarray or None
        The run's curve (times in s).
    ref_time, ref_values : ndarray or None
        The reference's curve.

    Returns
    -------
    float
        Relative error (dimensionless); NaN when the spans do not overlap or a curve is missing.
    """
    if values is None or ref_values is None or len(time) < 2 or len(ref_time) < 1:
        return math.nan
    inside = (ref_time >= time[0]) & (ref_time <= time[-1])
    scale = float(np.max(np.abs(ref_values)))
    if not inside.any() or scale == 0.0:
        return math.nan
    return float(np.max(np.abs(np.interp(ref_time[inside], time, values) - ref_values[inside]))) / scale


def count_curve_error(time, values, ref_time, ref_values) -> float:
    """int |n(t) - n_ref(t)| dt / int |n_ref(t)| dt over both spans, for piecewise-constant counts
    (a count recorded at a window's end holds until the next one).

    Parameters
    ----------
    time, values : ndarray or None
        The run's counts at its window ends (times in s).
    ref_time, ref_values : ndarray or None
        The reference's.

    Returns
    -------
    float
        Relative error (dimensionless); NaN when a curve is missing, the spans do not overlap or
        the reference's integral is 0.
    """
    if values is None or ref_values is None or len(time) < 1 or len(ref_time) < 1:
        return math.nan
    lo, hi = max(time[0], ref_time[0]), min(time[-1], ref_time[-1])
    if not hi > lo:
        return math.nan
    grid = np.unique(np.concatenate([[lo, hi], time[(time > lo) & (time < hi)],
                                     ref_time[(ref_time > lo) & (ref_time < hi)]]))
    left, width = grid[:-1], np.diff(grid)

    def held(t, n):   # the value recorded last at or before each left end
        return n[np.clip(np.searchsorted(t, left, side="right") - 1, 0, len(n) - 1)]

    run, ref = held(time, values), held(ref_time, ref_values)
    scale = float(np.sum(np.abs(ref) * width))
    return float(np.sum(np.abs(run - ref) * width)) / scale if scale > 0 else math.nan


def scalar_error(value, ref) -> float:
    """|value - ref| / |ref|.

    Parameters
    ----------
    value, ref : float or None

    Returns
    -------
    float
        Relative error (dimensionless); NaN if either is missing or not finite, or ref is 0.
    """
    if value is None or ref is None or not math.isfinite(value) or not math.isfinite(ref) or ref == 0.0:
        return math.nan
    return abs(value - ref) / abs(ref)


def joule_energy(run: RunData) -> float:
    """The run's total Joule energy (J), see the module docstring.

    Parameters
    ----------
    run : coupler.study.runs.RunData

    Returns
    -------
    float
        J (summary.json ``joule_energy``, else ``heat_in``); NaN if absent.
    """
    value = run.summary.get("joule_energy", run.summary.get("heat_in"))
    return math.nan if value is None else float(value)


def end_density(run: RunData) -> float:
    """Solid fraction of the final state.

    Parameters
    ----------
    run : coupler.study.runs.RunData

    Returns
    -------
    float
        Dimensionless; NaN without the data.
    """
    curve = solid_fraction_curve(run)
    return math.nan if curve is None else float(curve[1][-1])


def errors(run: RunData, ref: RunData) -> dict[str, float]:
    """Every observable's relative error of ``run`` against ``ref`` (NaN where a run lacks it).

    Parameters
    ----------
    run, ref : RunData
        Two runs of the same scene (same atoms).

    Returns
    -------
    dict
        observable name -> relative error (dimensionless).
    """
    if not np.array_equal(run.ids, ref.ids):
        raise ValueError("the run and the reference have different atoms (lost atoms?)")
    out = {}
    c, cr = run.coupling, ref.coupling
    for name, column in (("densification", "volume_fraction"), ("theta mean", "theta_mean"),
                         ("theta max", "theta_max")):
        out[name] = curve_error(c.get("time"), c.get(column), cr.get("time"), cr.get(column))
    solid, solid_ref = solid_fraction_curve(run), solid_fraction_curve(ref)
    out["solid fraction"] = curve_error(*solid, *solid_ref) if solid and solid_ref else math.nan
    out["end density"] = scalar_error(end_density(run), end_density(ref))
    out["joule energy"] = scalar_error(joule_energy(run), joule_energy(ref))
    if "bonds" in c and "bonds" in cr:
        out["bonds"] = count_curve_error(c.get("time"), c["bonds"], cr.get("time"), cr["bonds"])
    else:
        out["bonds"] = scalar_error(run.summary.get("bonds"), ref.summary.get("bonds"))
    if run.temperature is not None and ref.temperature is not None:
        out["theta per atom"] = float(np.linalg.norm(run.temperature - ref.temperature)
                                      / np.linalg.norm(ref.temperature))
    else:
        out["theta per atom"] = math.nan
    displacement = np.linalg.norm(run.positions - ref.positions, axis=1)
    out["positions per atom"] = float(np.sqrt(np.mean(displacement ** 2)) / np.mean(ref.radius))
    return out
