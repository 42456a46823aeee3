"""The predictor of ``sinter/stagger predictor none|linear|quadratic`` (coupler/coupling/predictor.py).

- Lagrange extrapolation through the last accepted windows reproduces polynomials of its order
  exactly, and misses the next order by the closed-form remainder;
- the history: begin / record / predict / checkpoint state;
- on the toy fix (tests/toyfix, a field contracting by q towards a fixed point moving linearly in
  time) the stagger's iterations and its eq-47 measure follow the closed form of the predicted
  first iterate, window by window: with a predictor every window after the first is accepted at
  K = 1 (without it every window takes K = 4, tests/test_toy_fix.py);
- on the reduced default scene (softening feeds the mechanics) with the predictor on, windows are
  accepted after one pass with w_theta <= TOL, and a run checkpointed mid-run and resumed ends
  bitwise in the straight run's state (the history is in the checkpoint).
"""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from conftest import REPO
from coupler.coupling.predictor import Predictor, lagrange_weights
from test_toy_fix import run_toy

# a time origin far from zero and unequal windows: the weights must not lose digits to either
T0 = 12.5
OFFSETS = [0.0, -0.004, -0.0065, -0.0115]
WINDOW = 0.005


def polynomial(t, degree):
    return sum(c * t ** k for k, c in enumerate((3.0, -2.0, 7.0, -40.0)[:degree + 1]))


@pytest.mark.parametrize("order", [0, 1, 2, 3])
def test_lagrange_weights_reproduce_polynomials_of_their_order(order):
    weights = lagrange_weights(OFFSETS[:order + 1], WINDOW)
    assert sum(weights) == pytest.approx(1.0, abs=1e-14)
    for degree in range(order + 1):
        exact = polynomial(WINDOW, degree)
        got = sum(w * polynomial(s, degree) for w, s in zip(weights, OFFSETS))
        assert got == pytest.approx(exact, rel=1e-13)


def test_linear_extrapolation_misses_a_parabola_by_the_remainder_term():
    # p(s) - P1(s) = p''/2 (s - s0)(s - s1), p'' = 14
    weights = lagrange_weights(OFFSETS[:2], WINDOW)
    got = sum(w * polynomial(s, 2) for w, s in zip(weights, OFFSETS))
    remainder = 7.0 * (WINDOW - OFFSETS[0]) * (WINDOW - OFFSETS[1])
    assert polynomial(WINDOW, 2) - got == pytest.approx(remainder, rel=1e-10)


def test_history_keeps_order_plus_one_points_and_predicts_only_from_its_newest_time():
    p = Predictor("quadratic")
    tags = np.arange(1.0, 6.0)
    # quadratic in time, no turning point in the history (where the limiter would step in)
    field = lambda t: {"temperature": 300.0 + tags * t + 40.0 * t ** 2}
    p.begin(T0 + OFFSETS[2], field(OFFSETS[2]))
    # one point: the accepted state itself
    assert p.predict(T0 + OFFSETS[2], 0.0025)["temperature"] == pytest.approx(field(OFFSETS[2])["temperature"])
    for s in OFFSETS[1::-1]:   # two more points: three kept
        p.record(T0 + s, field(s))
    assert len(p.times) == 3
    guess = p.predict(T0, WINDOW)["temperature"]   # the points are >= WINDOW/2 apart: all used
    np.testing.assert_allclose(guess, field(WINDOW)["temperature"], rtol=1e-13)
    assert p.predict(T0 + 1.0, WINDOW) is None   # not at the newest accepted time
    p.record(T0 + WINDOW, field(WINDOW))
    assert len(p.times) == 4 and p.times[0] == T0 + WINDOW   # order + 1 and spares kept
    # the same state at a run's start keeps the history; a changed field starts it over
    p.begin(T0 + WINDOW, field(WINDOW))
    assert len(p.times) == 4
    changed = {"temperature": field(WINDOW)["temperature"] + 1.0}
    p.begin(T0 + WINDOW, changed)
    assert len(p.times) == 1
    # atoms added: the history starts over
    p.record(T0 + 2 * WINDOW, {"temperature": np.zeros(7)})
    assert len(p.times) == 1
    # the checkpoint state round-trips; another predictor's history is not taken
    q = Predictor("quadratic")
    q.load_state(p.state())
    assert q.times == p.times and np.array_equal(q.values[0]["temperature"], p.values[0]["temperature"])
    r = Predictor("linear")
    r.load_state(p.state())
    assert r.times == []
    assert not Predictor("none").active


# ---- the toy fix: closed form of the predicted iteration ------------------------------------
Q, TOL, TARGET, RATE, DT, STEPS = 0.1, 1e-3, 2.0, 10.0, 0.005, 60


def toy_closed_form(order: int, windows: int):
    """(iterations, w at acceptance, accepted deviation d = u - c) per window, for every atom
    alike: c(t) = TARGET tag + RATE t is linear in t, so extrapolating u = c + d extrapolates d
    alone; the iterates contract, d^K = q d^{K-1}; eq 47: w_K = |d^K - d^{K-1}| / |d^K + RATE DT - d^L|."""
    history, out = [0.0], []   # accepted deviations, oldest first (setup writes u = c exactly)
    for _ in range(windows):
        points = history[-(order + 1):]
        coefficients = {1: [1.0], 2: [-1.0, 2.0], 3: [1.0, -3.0, 3.0], 4: [-1.0, 4.0, -6.0, 4.0]}[len(points)]
        d_prev = sum(c * d for c, d in zip(coefficients, points))
        if len(points) == 1:
            d_prev -= RATE * DT   # the accepted state as first iterate: c moved by RATE DT
        for k in range(1, 11):
            d = Q * d_prev
            w = abs(d - d_prev) / abs(d + RATE * DT - history[-1])
            if w <= TOL:
                break
            d_prev = d
        history.append(d)
        out.append((k, w, d))
    return out


@pytest.mark.parametrize("name,order", [("linear", 1), ("quadratic", 2), ("cubic", 3)])
def test_toy_windows_follow_the_closed_form_of_the_predicted_iteration(tmp_path, name, order):
    out = tmp_path / name
    done = run_toy(out, ("predictor", name), ("steps", STEPS))
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader(open(out / "coupling.csv")))
    expected = toy_closed_form(order, round(STEPS * 1e-3 / DT))
    assert len(rows) == len(expected) == 12
    tags = np.arange(1, 31)
    for n, (row, (k, w, d)) in enumerate(zip(rows, expected), start=1):
        assert int(row["iterations"]) == k, n
        # w is a ratio of sums of differences of values ~60 (round-off ~1e-14 each): 1e-9 absolute
        # is far above that and far below the w of the first windows (~1e-4 .. 1e-6)
        assert float(row["err_toy"]) == pytest.approx(w, abs=1e-9), n
        assert float(row["err_r"]) == 0.0
        assert float(row["toy_mean"]) == pytest.approx(TARGET * tags.mean() + RATE * n * DT + d, rel=1e-13)
    assert [int(r["iterations"]) for r in rows] == [4] + [1] * 11
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stagger"]["predictor"] == name and summary["iterations"] == 4 + 11


# ---- the reduced default scene: softening feeds the mechanics --------------------------------
SMALL = [["N", "60"], ["box_half_width", "0.3"], ["pour_time", "0.3"], ["hold_time", "0.05"],
         ["release_time", "0.1"], ["stagger_predictor", "quadratic"]]
FINAL_DUMP = ("write_dump all custom final.dump id x y z vx vy vz omegax omegay omegaz d_temperature "
              "d_stiffness modify sort id format float %.17g")


def test_default_scene_with_predictor_resumes_bitwise_and_accepts_single_passes(tmp_path, capsys):
    from coupler.runner import Runner
    from test_reliability import resume_copy

    script = tmp_path / "wrap.in.zohdi2014"
    script.write_text(f"include {REPO / 'lammps_inputs' / 'in.zohdi2014'}\n{FINAL_DUMP}\n")
    straight = tmp_path / "straight"
    assert Runner(script, straight, SMALL, quiet=True, checkpoint_every=0.4).execute() == 0, capsys.readouterr().err
    meta = json.loads(np.load(straight / "checkpoint.restart.sinter")["__meta__"].tobytes())
    assert meta["position"]["in_run"] and len(meta["predictor"]["times"]) >= 3   # history saved mid-run
    rows = list(csv.DictReader(open(straight / "coupling.csv")))
    single = [r for r in rows if int(r["iterations"]) == 1]
    after = [r for r in single if float(r["time"]) > meta["time"]]
    assert len(single) >= 10 and after   # the predictor is used, also after the checkpoint
    tol = json.loads((straight / "summary.json").read_text())["stagger"]["tol_theta"]
    assert all(float(r["err_theta"]) <= tol and float(r["err_r"]) == 0.0 for r in single)
    resumed = resume_copy(straight, tmp_path / "resumed")
    assert Runner(script, resumed, SMALL, quiet=True, checkpoint_every=0.4, resume=True).execute() == 0, \
        capsys.readouterr().err
    a, b = (np.loadtxt(f / "final.dump", skiprows=9) for f in (straight, resumed))
    assert a.shape == b.shape and a.shape[0] == 60
    assert np.array_equal(a, b), np.abs(a - b).max(axis=0)   # bitwise
    assert (resumed / "coupling.csv").read_text() == (straight / "coupling.csv").read_text()


# ---- early_reject: a window that cannot reach TOL by K_d at its rate ----------------------------
def toy_violations(q: float, tol: float, kd: int) -> dict:
    """Z_K of the toy field (one contraction factor q): w_K = q^{K-1} (1 - q) / (1 - q^K)."""
    return {k: q ** (k - 1) * (1 - q) / (1 - q ** k) / tol for k in range(1, kd + 1)}


@pytest.mark.parametrize("q,converges_at", [(0.5, 10), (0.7, None), (0.9, None), (0.2, 6)])
def test_early_reject_stops_only_iterations_that_cannot_reach_tol_by_kd(q, converges_at):
    from coupler.coupling.controller import WindowController
    from coupler.coupling.settings import StaggerSettings

    settings = StaggerSettings(iterations=10, early_reject=True)
    control = WindowController(settings, 1e-9, 0.005)
    z = toy_violations(q, 1e-3, 10)
    first_met = next((k for k in range(2, 11) if z[k] <= 1.0), None)
    assert first_met == converges_at
    stopped = next((k for k in range(2, 11) if z[k] > 1.0 and control.hopeless(z[k], z.get(k - 2) if k >= 4 else None, k)),
                   None)
    if converges_at is not None:
        assert stopped is None or stopped > converges_at   # a window that would converge is never cut short
    else:
        assert stopped == 4   # the plain iteration would be rejected at K_d = 10: now at K = 4
    assert not WindowController(StaggerSettings(iterations=10), 1e-9, 0.005).hopeless(z[4], z[2], 4)


def test_early_reject_leaves_a_converging_run_unchanged(tmp_path):
    """q = 0.5: every toy window converges at K = 10 = K_d; early_reject must not cut one short."""
    csvs = []
    for flag in ("no", "yes"):
        out = tmp_path / flag
        done = run_toy(out, ("q", 0.5), ("steps", 10), ("early", flag))
        assert done.returncode == 0, done.stderr
        csvs.append((out / "coupling.csv").read_text())
        rows = list(csv.DictReader(open(out / "coupling.csv")))
        assert [int(r["iterations"]) for r in rows] == [10, 10]
    assert csvs[0] == csvs[1]


def test_a_window_cut_short_is_skipped_in_the_extrapolation():
    """Points closer than MIN_SPACING windows to the next newer one are not used (their Lagrange
    weights would be ~ (window / spacing)^order): a quadratic through the spaced points is exact."""
    p = Predictor("quadratic")
    f = lambda t: {"u": np.array([2.0 + 3.0 * t - 50.0 * t ** 2])}
    times = [-0.0102, -0.0052, -0.0002, 0.0]   # the newest window 0.2 ms: an output step cut it short
    p.begin(T0 + times[0], f(times[0]))
    for t in times[1:]:
        p.record(T0 + t, f(t))
    guess = p.predict(T0, WINDOW)["u"]
    assert guess == pytest.approx(f(WINDOW)["u"], rel=1e-12)
    offsets = [0.0, -0.0052, -0.0102]
    assert lagrange_weights([0.0, -0.0002, -0.0052], WINDOW)[1] < -50   # what skipping avoids
    assert max(abs(w) for w in lagrange_weights(offsets, WINDOW)) < 4


def test_predictor_gives_the_same_answer_on_two_ranks(tmp_path):
    """The reduced default scene with ``predictor cubic`` and ``early_reject yes`` under mpirun -np 2
    follows the 1-rank run as the paper's scheme does (tests/test_zohdi2014.py): the same windows,
    iterations (221 of 443 windows accepted after one pass), rejections and bonds, and per atom id
    positions to 1e-9 m and fields to DECOMPOSITION_RTOL. The extrapolation is built from
    tag-indexed history, the same on every rank, and the K = 1 test from global sums, so the ranks
    differ only by the order of the solves' sums. (Measured on the full scene, 949 windows: 1457
    iterations on both, end volume fraction 1.0113423310563563 against ...667.)"""
    import os
    import subprocess
    import sys
    from pathlib import Path

    decomposition_rtol = 1e-9   # the decomposition only reorders sums
    scene = REPO / "lammps_inputs" / "in.zohdi2014"
    args = ["-var", "N", "62", "-var", "box_half_width", "0.25", "-var", "pour_time", "0.8", "-var", "hold_time",
            "0.1", "-var", "release_time", "0.05", "-var", "stagger_predictor", "cubic",
            "-var", "stagger_early_reject", "yes",
            "-var", "current_rtol", "1e-12"]   # the CG far below the per-atom 1e-9 (not auto's 5e-8)
    mpirun = Path(sys.executable).with_name("mpirun")
    env = dict(os.environ, OMP_NUM_THREADS="1")
    for ranks in (1, 2):
        launch = [str(mpirun), "-np", "2"] if ranks == 2 else []
        done = subprocess.run([*launch, sys.executable, "-m", "coupler", "run", str(scene), "--out",
                               str(tmp_path / str(ranks)), "--quiet", *args], capture_output=True, text=True,
                              timeout=600, env=env)
        assert done.returncode == 0, done.stderr[-3000:]
    s1, s2 = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("1", "2"))
    assert s1["stagger"]["predictor"] == "cubic" and s2["ranks"] == 2
    for key in ("coupling_steps", "iterations", "rejections", "bonds"):
        assert s1[key] == s2[key], key
    rows = [list(csv.DictReader(open(tmp_path / d / "coupling.csv"))) for d in ("1", "2")]
    assert [r["iterations"] for r in rows[0]] == [r["iterations"] for r in rows[1]]
    assert sum(r["iterations"] == "1" for r in rows[0]) >= 50   # the predictor's K = 1 acceptance is exercised
    for column in ("volume_fraction", "theta_mean", "theta_max"):
        a, b = (np.array([float(r[column]) for r in t]) for t in rows)
        np.testing.assert_allclose(a, b, rtol=decomposition_rtol, atol=0.0, err_msg=column)
    for phase in ("compact", "hold"):
        one, two = (np.loadtxt(tmp_path / d / f"snapshot.end_{phase}.lammpstrj", skiprows=9) for d in ("1", "2"))
        np.testing.assert_array_equal(one[:, 0], two[:, 0])   # ids (sorted by the dump)
        np.testing.assert_allclose(one[:, 3:6], two[:, 3:6], rtol=0, atol=1e-9, err_msg=phase)   # x y z (m)
        np.testing.assert_allclose(one[:, 9:], two[:, 9:], rtol=decomposition_rtol, atol=1e-300, err_msg=phase)
