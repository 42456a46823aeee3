"""A new sinter fix needs only its own module: the toy fix of tests/toyfix/fix_toy.py, found through
SINTER_FIX_PATH, with no other file edited, appears in coupling.csv (its column and its error
measure), on the terminal, in a dump (its per-atom field), in summary.json and in ``sinter post``
-- and the stagger converges its field with the paper's measure (eq 47) as the closed form says.

The toy field contracts towards a moving fixed point, u^K - c = q^K (u^L - c) in every window, so
w_K = q^{K-1} (1 - q) / (1 - q^K): with q = 0.1 and TOL 1e-3 every window takes K = 4 iterations
(w_3 = 9.0e-3 > TOL >= w_4 = 9.0009e-4), and the accepted deviation d = u - c obeys
d_n = q^4 (d_{n-1} - R dt) per atom. Also: on the same fix with eight contraction factors of both
signs up to 0.95 (a stiff fixed point), IQN-ILS needs fewer stagger iterations than Aitken, and
Aitken fewer than the plain fixed point.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from conftest import MPIRUN, REPO, subprocess_env
from coupler.coupling_csv import read_coupling_rows

TOY = REPO / "tests" / "toyfix"
Q, TOL, TARGET, RATE, DT = 0.1, 1e-3, 2.0, 10.0, 0.005


def read_dump(path) -> dict[int, dict[str, np.ndarray]]:
    """Every frame of a text ``dump custom``: step -> column -> values sorted by id."""
    frames, lines, k = {}, path.read_text().splitlines(), 0
    while k < len(lines):
        step, count = int(lines[k + 1]), int(lines[k + 3])
        names = lines[k + 8].split()[2:]
        table = np.loadtxt(lines[k + 9:k + 9 + count], ndmin=2)
        table = table[np.argsort(table[:, names.index("id")])]
        frames[step] = {name: table[:, c] for c, name in enumerate(names)}
        k += 9 + count
    return frames


def run_toy(out, *variables, quiet=True):
    env = subprocess_env()
    env["SINTER_FIX_PATH"] = str(TOY)
    args = [sys.executable, "-m", "coupler", "run", str(TOY / "in.toy"), "--out", str(out)]
    args += ["--quiet"] if quiet else []
    for name, value in variables:
        args += ["-var", name, str(value)]
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def toy_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("toy") / "run"
    result = run_toy(out, quiet=False)
    assert result.returncode == 0, result.stderr
    return out, result


def test_nothing_outside_the_toy_module_names_it():
    for folder in ("coupler", "fixes"):
        for path in (REPO / folder).rglob("*.py"):
            assert not re.search(r"\btoy\b", path.read_text(), re.I), path


def test_coupling_csv_has_its_column_and_its_convergence_measure(toy_run):
    out, result = toy_run
    rows = read_coupling_rows(out / "coupling.csv")
    assert len(rows) == 4 and {"toy_mean", "err_toy", "err_r"} <= set(rows[0])
    k = 4
    expected_w = Q ** (k - 1) * (1 - Q) / (1 - Q ** k)
    deviation = 0.0
    tags = np.arange(1, 31)
    for n, row in enumerate(rows, start=1):
        assert int(row["iterations"]) == k
        # relative round-off of differences ~5e-5 of values ~60: 1e-8 is far above it
        assert float(row["err_toy"]) == pytest.approx(expected_w, rel=1e-8)
        assert float(row["err_r"]) == 0.0   # the mechanics ran once per window
        deviation = Q ** k * (deviation - RATE * DT)
        mean = TARGET * tags.mean() + RATE * n * DT + deviation
        assert float(row["toy_mean"]) == pytest.approx(mean, rel=1e-13)
    # its global output in LAMMPS's own thermo output (f_t[1]), the accepted states' values
    lines = result.stdout.splitlines()
    start = next(k for k, line in enumerate(lines) if line.split() == ["Step", "Time", "f_t[1]"])
    shown = {int(w[0]): float(w[2]) for w in (line.split() for line in lines[start + 1:start + 6]) if len(w) == 3}
    assert sorted(shown) == [0, 5, 10, 15, 20]
    for row in rows:
        assert shown[int(row["step"])] == pytest.approx(float(row["toy_mean"]), rel=1e-7)


def test_dump_has_its_field_per_atom_id(toy_run):
    out, _ = toy_run
    frames = read_dump(out / "dump.toy.lammpstrj")
    deviation, checked = {0: 0.0}, 0
    for n in range(1, 5):
        deviation[5 * n] = Q ** 4 * (deviation[5 * (n - 1)] - RATE * DT)
    for step, frame in frames.items():
        ids = frame["id"].astype(int)
        expected = TARGET * ids + RATE * step * 1e-3 + deviation[step]
        np.testing.assert_allclose(frame["d_toy"], expected, rtol=1e-13)
        checked += 1
    assert checked >= 3


def test_summary_and_sinter_post_see_its_field(toy_run):
    out, _ = toy_run
    summary = json.loads((out / "summary.json").read_text())
    assert summary["post_fields"] == {"toy": {"unit": "toy", "description": "toy field u"}}
    assert summary["toy_updates"] == summary["iterations"] == 16
    done = subprocess.run([sys.executable, "-m", "coupler", "post", str(out), "--quiet"], env=subprocess_env(),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "toy mean" in done.stdout
    table = np.genfromtxt(out / "post" / "field_toy.csv", delimiter=",", names=True)
    frames = read_dump(out / "dump.toy.lammpstrj")
    for row in np.atleast_1d(table):
        # the header carries the field's unit: "mean [toy]" (numpy names it mean_toy)
        assert row["mean_toy"] == pytest.approx(frames[int(row["step"])]["d_toy"].mean(), rel=1e-13)


def test_a_fix_whose_mask_disagrees_with_its_hooks_is_refused(tmp_path):
    """The stage mask is checked before anything runs: a fix implementing accept without
    declaring it stops with one line, exit 2."""
    bad = tmp_path / "fix_badmask.py"
    bad.write_text((TOY / "fix_toy.py").read_text().replace('style = "toy"', 'style = "badmask"')
                   .replace("    def summary(self) -> dict:", "    def accept(self, ctx) -> None:\n        pass\n\n"
                            "    def summary(self) -> dict:"))
    script = tmp_path / "in.bad"
    script.write_text((TOY / "in.toy").read_text().replace("sinter/toy", "sinter/badmask"))
    env = subprocess_env()
    env["SINTER_FIX_PATH"] = os.pathsep.join([str(tmp_path)])
    done = subprocess.run([sys.executable, "-m", "coupler", "run", str(script), "--out", str(tmp_path / "o"),
                           "--quiet"], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert "implements accept but its mask does not declare it" in done.stderr
    assert "Traceback" not in done.stderr


def test_iqn_ils_beats_aitken_on_a_stiff_coupled_fixed_point(tmp_path):
    iterations = {}
    for acceleration in ("none", "aitken", "iqn-ils"):
        out = tmp_path / acceleration
        done = run_toy(out, ("spread", "yes"), ("q", 0.95), ("tol", 1e-6), ("kd", 400), ("accel", acceleration))
        assert done.returncode == 0, done.stderr
        summary = json.loads((out / "summary.json").read_text())
        assert summary["stagger"]["acceleration"] == acceleration and summary["rejections"] == 0
        iterations[acceleration] = summary["iterations"] / summary["coupling_steps"]
    # eight distinct factors: IQN-ILS (GMRES-like) needs at most 8 + 1 evaluations per window
    assert iterations["iqn-ils"] <= 9 < iterations["aitken"] < iterations["none"], iterations


def test_a_nan_on_one_rank_stops_both_ranks_with_the_diagnostic(tmp_path):
    """From t = 0.012 s the toy field of atom 1 is NaN, on the one rank that owns it: both ranks
    see the window fail (the finiteness flags travel with eq 47's sums, one reduction), halve it
    down to dt_min together and stop with exit 1, the diagnostic and the last good state; the
    windows before the NaN were accepted."""
    env = subprocess_env()
    env["SINTER_FIX_PATH"] = str(TOY)
    out = tmp_path / "run"
    args = [str(MPIRUN), "-np", "2", sys.executable, "-m", "coupler", "run", str(TOY / "in.toy"), "--out", str(out),
            "--quiet", "-var", "nan_after", "0.012", "-var", "steps", "40"]
    result = subprocess.run(args, env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 1, result.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ranks"] == 2 and "a NaN or inf appeared" in summary["exit"]
    assert (out / "last_good.restart").exists()
    times = [float(row["time"]) for row in read_coupling_rows(out / "coupling.csv")]
    # windows of 0.005 s to 0.010 s, then halved ones up to 0.012 s (a NaN only after it)
    assert times[:2] == pytest.approx([0.005, 0.010], abs=1e-12) and 0.010 < max(times) <= 0.012 + 1e-12
