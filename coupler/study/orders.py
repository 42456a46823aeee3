"""Observed order of convergence in the window size, and the cheapest setting for a target error.

Order: for a window ladder h_1 > h_2 > ... of one scene, coupling and TOL, the errors e_k against
the reference are fitted as e = C h^p by least squares in log e against log h; ``quality`` is the
fit's coefficient of determination R^2 (1: the points lie on a power law). Only rungs whose error is
resolved -- above the floor, the largest of the noise floor, the reference's own error in the
window and round-off (coupler.study.core) -- enter the fit. The order from successive rungs, p_k = log(e_k / e_{k+1}) / log(h_k / h_{k+1}), is reported
beside it.

Target: a setting meets a target error t for an observable when its error against the reference
plus the reference's own error is at most t (a bound on its error against the converged answer);
a target is certifiable at all only where the reference's own error and the noise floor are both
at most t / 3 (coupler.study.ladder.SMALL): an error bound dominated by the reference's own error
would certify the reference, not the setting.
"""
from __future__ import annotations

import math

import numpy as np

TARGETS = (0.1, 0.01, 0.001)


def fit_order(windows, errors, floor: float = 0.0) -> dict:
    """Least-squares power law e = C h^p over the resolved rungs.

    Parameters
    ----------
    windows : sequence of float
        Window sizes h (s).
    errors : sequence of float
        Relative errors at those windows (NaN: not measured).
    floor : float
        Errors at or below it are not resolved and are left out.

    Returns
    -------
    dict
        ``order`` p, ``quality`` R^2 (NaN with fewer than three points), ``points`` used,
        ``steps``: [(coarser window, finer window, successive order)] over neighbouring rungs (all measured ones).
    """
    h = np.asarray(windows, dtype=float)
    e = np.asarray(errors, dtype=float)
    order = np.argsort(-h)
    h, e = h[order], e[order]
    steps = []
    for k in range(len(h) - 1):
        if e[k] > 0 and e[k + 1] > 0 and np.isfinite(e[k]) and np.isfinite(e[k + 1]):
            steps.append((float(h[k]), float(h[k + 1]), float(np.log(e[k] / e[k + 1]) / np.log(h[k] / h[k + 1]))))
    use = np.isfinite(e) & (e > floor) & (e > 0)
    out = {"order": math.nan, "quality": math.nan, "points": int(use.sum()), "steps": steps}
    if use.sum() < 2:
        return out
    x, y = np.log(h[use]), np.log(e[use])
    slope, intercept = np.polyfit(x, y, 1)
    out["order"] = float(slope)
    if use.sum() >= 3:
        residual = y - (slope * x + intercept)
        total = float(np.sum((y - y.mean()) ** 2))
        out["quality"] = 1.0 - float(np.sum(residual ** 2)) / total if total > 0 else math.nan
    return out


def cheapest(candidates: list[dict], target: float, reference_error: float, noise_floor: float,
             small: float = 1.0 / 3.0) -> dict:
    """The cheapest candidate meeting ``target`` (see the module docstring).

    Parameters
    ----------
    candidates : list of dict
        Each with ``value`` (relative error against the reference) and ``cpu_seconds`` (the cost).
    target : float
        Relative error wanted.
    reference_error, noise_floor : float
        The reference's own error and the noise floor of this observable.
    small : float
        The target is certifiable only where both are at most ``small`` x target.

    Returns
    -------
    dict
        The chosen candidate with ``note`` "met", or {"note": why none qualifies}.
    """
    ref, noise = _finite(reference_error), _finite(noise_floor)
    if max(ref, noise) > small * target:
        what = "the reference's own error" if ref >= noise else "the noise floor"
        return {"note": f"not certifiable: {what} {max(ref, noise):.1e} > {small:.2g} x target"}
    meeting = [c for c in candidates if math.isfinite(c["value"]) and c["value"] + ref <= target]
    if not meeting:
        return {"note": "no measured setting"}
    best = min(meeting, key=lambda c: c["cpu_seconds"])
    return dict(best, note="met")


def _finite(value) -> float:
    return float(value) if value is not None and math.isfinite(value) else 0.0
