"""The adaptive stagger (the paper's Algorithm 1, issue 5), on real LAMMPS scenes.

tests/scenes/in.soft_bed: a bed whose contacts soften as it heats (mechanics <-> temperature
feedback), so windows iterate; with K_d = 2 and a tight TOL many windows are rejected.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from coupler import stagger as stagger_module
from coupler.coupling.loop import WindowLoop
from coupler.coupling.measures import relative_change
from coupler.runner import Runner
from coupler.coupling_csv import read_coupling_rows

SCENES = Path(__file__).parent / "scenes"
SOFT_BED = SCENES / "in.soft_bed"
ZOHDI = Path(__file__).resolve().parents[1] / "lammps_inputs" / "in.zohdi2014"


def sinter_run(script: Path, out: Path, *variables: str) -> Path:
    args = []
    for pair in zip(variables[::2], variables[1::2]):
        args += ["-var", *pair]
    done = subprocess.run([sys.executable, "-m", "coupler", "run", str(script), "--out", str(out), "--quiet",
                           *args], capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, OMP_NUM_THREADS="1"))
    assert done.returncode == 0, done.stderr
    return out


def rows(out: Path) -> list[dict]:
    return read_coupling_rows(out / "coupling.csv")


def summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def test_every_accepted_window_meets_the_tolerance(tmp_path):
    """Z_K <= 1 for every accepted window: w_r <= TOL_r and w_theta <= TOL_theta, K <= K_d."""
    tol = 1e-5
    out = sinter_run(SOFT_BED, tmp_path / "run", "tol", str(tol))
    table = rows(out)
    assert len(table) == summary(out)["coupling_steps"] > 50
    assert max(float(r["err_r"]) for r in table) <= tol
    assert max(float(r["err_theta"]) for r in table) <= tol
    assert max(int(r["iterations"]) for r in table) <= 10
    # the feedback is real: some windows needed more than the minimum of two iterations
    assert any(int(r["iterations"]) > 2 for r in table)


def test_dt_shrinks_at_hard_events_and_recovers(tmp_path):
    """The reduced paper scene: the bed's impact on the electrode during pouring forces smaller
    windows (rejections), after which dt grows back to dt_max in the quiet phase."""
    # seed 5972: a bed whose impact is hard enough to be rejected once (with windows of whole
    # steps of the scene's timestep; the default seed's pour then passes without a rejection)
    out = sinter_run(ZOHDI, tmp_path / "run", "N", "62", "box_half_width", "0.25", "pour_time", "1.0",
                     "hold_time", "0.1", "release_time", "0.2", "seed", "5972")
    table = rows(out)
    time = np.array([float(r["time"]) for r in table])
    dt = np.array([float(r["dt"]) for r in table])
    dt_max = summary(out)["stagger"]["dt_max"]
    pouring = time < 1.0
    # windows are also split evenly to end on output steps (dump, print, thermo every N, as lmp
    # writes them) and clipped at a run's end: a shrink of the controller's is the window accepted
    # after a rejection (coupling.csv's cumulative `rejected` rises)
    rejected = np.array([int(r["rejected"]) for r in table])
    shrunk = pouring & (np.diff(np.concatenate([[0], rejected])) > 0) & (dt < 0.75 * dt_max)
    assert shrunk.any(), "no window was shortened during the pour"
    after = time > time[shrunk].max()
    # windows that end on a phase boundary are clipped, not shrunk: look at the longest ones; a
    # window is whole steps of the script's timestep, so "back at dt_max" is the largest number of
    # steps that fit in it (within one step of dt_max; the shortest window is at most one step)
    full = dt_max - np.min(dt) * (1 + 1e-9)
    assert np.max(dt[after & (time < 1.0)]) >= full or np.median(dt[after]) >= full


def test_rejected_window_restores_the_state_exactly(tmp_path, monkeypatch):
    """When a window is rejected (Z > 1 at K = K_d), everything a redo starts from -- positions,
    velocities, spins, forces, torques, every per-atom field, step and time -- is bitwise the
    state of the checkpoint at the window's start, so the redo is as if the rejected attempt
    had never run."""
    seen = {"checks": 0, "mismatch": []}
    real_window = WindowLoop.window

    def watched_window(loop, window, mech_dt_cap, controller):
        self = loop.host
        start = self._full_state()
        original_reject = [fx.reject for fx in self.fixes]

        def compare(ctx, _reject=None):
            now = self._full_state()
            seen["checks"] += 1
            for key in start:
                if not np.array_equal(start[key], now[key]):
                    seen["mismatch"].append(key)
            return _reject(ctx)

        for fx, rej in zip(self.fixes, original_reject):
            fx.reject = lambda ctx, _rej=rej: compare(ctx, _rej)
        try:
            return real_window(loop, window, mech_dt_cap, controller)
        finally:
            for fx, rej in zip(self.fixes, original_reject):
                fx.reject = rej

    def full_state(self):
        eng = self.engine
        state = {"step": np.array([eng.step]), "time": np.array([eng.time])}
        tags = eng.tags()
        order = np.argsort(tags)
        for name in ("x", "v", "omega", "f", "torque"):
            state[name] = eng.atoms(name)[order].copy()
        for name in eng.fields:
            state["d_" + name] = eng.field(name)[order].copy()
        return state

    monkeypatch.setattr(WindowLoop, "window", watched_window)
    monkeypatch.setattr(stagger_module.Stagger, "_full_state", full_state, raising=False)
    out = tmp_path / "run"
    cwd = os.getcwd()
    try:
        status = Runner(SOFT_BED, out, [["tol", "1e-7"], ["kd", "2"], ["steps", "250"]], quiet=True).execute()
    finally:
        os.chdir(cwd)
    assert status == 0
    assert summary(out)["rejections"] > 0 and seen["checks"] > 0
    assert seen["mismatch"] == []


def test_mechanics_runs_once_per_window_without_feedback(tmp_path):
    """Current and heat do not act on the mechanics: a second iteration would reproduce the
    first exactly, so every window takes one LAMMPS pass (the paper's loop reduces to it)."""
    out = sinter_run(SCENES / "in.restart_bed", tmp_path / "run", "half", "100")
    s = summary(out)
    assert s["iterations"] == s["coupling_steps"]
    assert s["lammps_steps"] == 200     # run 100 + run 100 of the script's 1e-3 s steps
    assert s["rejections"] == 0


def test_temperatures_set_between_runs_are_the_new_state(tmp_path):
    """A `set ... d_temperature` between two coupled runs is the state the next run starts from."""
    script = tmp_path / "in.reheat"
    script.write_text(SOFT_BED.read_text().replace(
        "run             ${steps}\n",
        "run             ${steps}\nset             atom 1 d_temperature 5000.0\nrun             5\n"))
    (tmp_path / "restart_bed_create.in").write_text((SCENES / "restart_bed_create.in").read_text())
    out = sinter_run(script, tmp_path / "run", "steps", "100")
    final = np.loadtxt(out / "final.dump", skiprows=9)
    atom1 = final[final[:, 0] == 1][0]
    # one coupling window of conduction cannot undo a 4700 K jump through A/d ~ 1e-3 m contacts
    assert atom1[7] > 4000.0


def test_position_error_is_the_papers_per_particle_euclidean_norm():
    """w_r = sum_i ||r_i^K - r_i^{K-1}|| / sum_i ||r_i^K - r_i^L|| (docs/model.md sec. 6, step 3): the
    Euclidean length per particle, not the sum of absolute components (which weights a diagonal
    displacement sqrt(3) times more). Two particles, tag-indexed rows as the stagger holds them;
    temperatures (1-D) keep |.|."""
    start = np.zeros((2, 3))
    now = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 2.0]])              # lengths 5 and 2
    prev = now - np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 0.0]])     # iterate change sqrt(3) and 0
    error = relative_change(now, prev, start)
    assert error == np.sqrt(3.0) / 7.0                           # the L1 sum would give 3 / 9
    theta = relative_change(np.array([2.0, -1.0]), np.array([1.0, -1.0]), np.zeros(2))
    assert theta == 1.0 / 3.0
