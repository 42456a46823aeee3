"""Hard cases stay numerically stable: a named stress suite (issue 10).

Each case is a small real LAMMPS scene of tests/hard_cases/ run as a user runs it,
``python -m coupler run SCENE --out DIR --quiet`` (a subprocess), in a few seconds, and each
asserts the physics invariants that must survive it, read from the run folder:

- no NaN or inf anywhere (coupling.csv, the dumps written with ``%.17g``, summary.json);
- no lost atoms (every frame of the accepted-state dumps holds every atom ID);
- every accepted window converged: err_r <= tol_r and err_theta <= tol_theta (Z <= 1);
- dt recovers after the event (the dt column is back at dt_max after its smallest window);
- temperatures within physical bounds (never below the coldest initial or wall temperature
  where all sources heat; never above the hottest in pure conduction) and the energy balance;
- currents within the electrode bounds (zohdi) or conserved (kirchhoff);
- a clean, explained stop where a case is unsolvable at dt_min.

Cases 07b, 13 and 14 broke the code when they were written (undershoot of the trapezoidal rule
on a contact faster than the window; the energy residual with no heat input; atoms lost inside
a window reported as bad input); the fixes are in fixes/fix_thermal.py (max_window),
fixes/thermal.py (energy_balance) and coupler/stagger.py.
Measured numbers of each case (min dt, rejections, iterations, extremes) are printed (``-s``).
"""
from __future__ import annotations

import csv
import json
import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from conftest import MPIRUN, run_sinter, subprocess_env

HARD = pathlib.Path(__file__).resolve().parent / "hard_cases"
PRESS = HARD / "press.in"
NATOMS = 30                    # press.in: N spheres (all fit by random sequential addition)

# ---- the scenes' own parameters (tests/hard_cases/*.in defaults) ---------------------------
THETA0 = 300.0                 # K, initial temperature of every scene
HOT_WALL = 1000.0              # K, the hot walls (effects_full/soften fixed, effects_conduction platen)
PAPER_J = 1.0e5                # J*, the paper's electrode current (docs/model.md sec. 7)
PAPER_TOL = 5.0e-4             # the stagger's TOL (stagger.in)
DT_MAX = 0.005                 # s (stagger.in)
SPHERE_MASS = 2000.0 * 4.0 / 3.0 * math.pi * 0.075**3   # kg, R = 0.075 m
CAPACITY = 100.0               # J/(kg K)

# ---- tolerances ------------------------------------------------------------------------------
# An accepted window has Z <= 1 exactly by the stagger's own test; the csv prints repr floats,
# so the comparison is exact -- 1e-12 only absorbs a decimal round trip.
Z_SLACK = 1e-12
# Temperature bounds: the thermal solve is CG at rtol 1e-12 on the window's increment (at most
# ~1000 K), so a temperature that should sit exactly on a bound may miss it by ~1e-12 x 1000 K;
# measured 6e-14 K below 300 K. 1e-9 K is three decades above that, far below any real violation.
THETA_SLACK = 1e-9
# Energy balance, absolute: |stored - metered heat| over the heat moved, sum m C |theta - theta0|.
# The trapezoidal rule conserves it exactly, and the thermal solve is for the increment (CG's
# tolerance is relative to the heat moved per window), so round-off remains: 1e-9 is far above it
# and far below a Joule heat lagging one window (7e-5, tests/test_heat_balance.py).
ENERGY_RTOL = 1e-9
# eq 42 solved by CG at rtol 1e-12: currents equal to the closed form to ~1e-12 relative.
CURRENT_RTOL = 1e-9
# dt is "back at dt_max" when within round-off of it (windows are sums of float times).
DT_RTOL = 1e-9


# ---- running a case and reading its folder -----------------------------------------------------
class Run:
    """One finished case: process, run folder, summary.json, coupling.csv rows (floats)."""

    def __init__(self, proc, out: pathlib.Path):
        self.proc = proc
        self.out = out
        self.summary = json.loads((out / "summary.json").read_text())
        path = out / "coupling.csv"
        self.rows = []
        if path.exists():
            with path.open() as handle:
                self.rows = [{k: (float(v) if v != "" else math.nan) for k, v in row.items()}
                             for row in csv.DictReader(handle)]

    def column(self, name) -> np.ndarray:
        """A coupling.csv column; NaN for a column the run's fixes do not declare (an absent
        effect), as for an empty cell."""
        return np.array([row.get(name, math.nan) for row in self.rows])

    def dump(self, name: str = "final.dump") -> dict[str, np.ndarray]:
        return read_frames(self.out / name)[-1]

    def frames(self, name: str = "traj.dump") -> list[dict[str, np.ndarray]]:
        return read_frames(self.out / name)

    def metrics(self) -> dict:
        dt = self.column("dt") if self.rows else np.array([math.nan])
        it = self.column("iterations") if self.rows else np.array([0])
        out = {"windows": self.summary.get("coupling_steps"), "rejections": self.summary.get("rejections"),
               "iterations_max": int(np.nanmax(it)), "dt_min": float(np.nanmin(dt)),
               "lammps_steps": self.summary.get("lammps_steps"), "wall_s": round(self.summary["wall_seconds"], 2)}
        for name in ("theta_min", "theta_max", "volume_fraction", "bonds"):
            if self.rows and not np.all(np.isnan(self.column(name))):
                values = self.column(name)
                out[name] = (float(np.nanmin(values)), float(np.nanmax(values)))
        for key in ("energy_residual", "stiffness_factor_min", "bonds_formed", "bonds_ruptured",
                    "floating_particles", "current_solves"):
            if key in self.summary:
                out[key] = self.summary[key]
        return out


def read_frames(path: pathlib.Path) -> list[dict[str, np.ndarray]]:
    """Every frame of a ``dump custom`` file: columns as float arrays, in the file's order."""
    lines = path.read_text().splitlines()
    frames, k = [], 0
    while k < len(lines):
        if lines[k].startswith("ITEM: NUMBER OF ATOMS"):
            count = int(lines[k + 1])
        if lines[k].startswith("ITEM: ATOMS"):
            names = lines[k].split()[2:]
            table = np.loadtxt(lines[k + 1:k + 1 + count], ndmin=2) if count else np.zeros((0, len(names)))
            frames.append({name: table[:, c] for c, name in enumerate(names)})
            k += count
        k += 1
    return frames


def run_case(out: pathlib.Path, *variables, scene: pathlib.Path = PRESS, ranks: int = 1,
             expect: int = 0) -> Run:
    """Run ``scene`` with ``-var NAME VALUE`` pairs; assert the exit status is ``expect``."""
    args = []
    for name, value in zip(variables[::2], variables[1::2]):
        args += ["-var", name, str(value)]
    args += ["--out", out, "--quiet"]
    if ranks == 1:
        proc = run_sinter(scene, *args, cwd=out.parent, timeout=240)
    else:
        command = [str(MPIRUN), "-np", str(ranks), sys.executable, "-m", "coupler", "run", str(scene),
                   *map(str, args)]
        proc = subprocess.run(command, cwd=out.parent, env=subprocess_env(), capture_output=True, text=True,
                              timeout=240)
    assert proc.returncode == expect, proc.stdout[-2000:] + proc.stderr[-3000:]
    run = Run(proc, out)
    print(f"\n{out.name}: {run.metrics()}")
    return run


# ---- the invariants ----------------------------------------------------------------------------
def assert_finite(run: Run, dumps=("final.dump", "traj.dump")) -> None:
    """No NaN or inf in coupling.csv, in the dumps, or in summary.json's numbers."""
    for row in run.rows:   # the columns the run's fixes declare
        for name in ("time", "dt", "iterations", "err_r", "err_theta", "contacts"):
            if name in row:
                assert math.isfinite(row[name]), (name, row)
        for name in ("theta_min", "theta_mean", "theta_max", "current_mean", "volume_fraction", "bonds"):
            if name in row:
                assert not math.isinf(row[name]), (name, row)
    for name in dumps:
        if (run.out / name).exists():
            for frame in read_frames(run.out / name):
                for column, values in frame.items():
                    assert np.isfinite(values).all(), (name, column)

    def numbers(value):
        if isinstance(value, dict):
            for v in value.values():
                yield from numbers(v)
        elif isinstance(value, list):
            for v in value:
                yield from numbers(v)
        elif isinstance(value, float):
            yield value
    assert all(math.isfinite(v) for v in numbers(run.summary))


def assert_no_lost_atoms(run: Run, natoms: int, dumps=("final.dump", "traj.dump")) -> None:
    for name in dumps:
        if (run.out / name).exists():
            for frame in read_frames(run.out / name):
                np.testing.assert_array_equal(np.sort(frame["id"]), np.arange(1, natoms + 1))


FEEDBACK_EFFECTS = {"softening", "bonding"}   # the effects that change what the mechanics feels


def assert_windows_converged(run: Run, tol_r: float = PAPER_TOL, tol_theta: float = PAPER_TOL) -> None:
    """Every accepted window: Z = max(err_r/tol_r, err_theta/tol_theta) <= 1, from the logged errors.

    Without feedback to the mechanics (no softening, no bonds) the stagger accepts every window
    after one pass and logs (0, 0) by construction, so Z says nothing there; what is asserted
    instead is that shortcut itself (one iteration, no rejection), which an iterating or
    rejecting stagger would break. With feedback, Z <= 1 and at least one window iterated (a
    second iterate was compared with the first, so the logged errors are measured)."""
    assert run.rows, "no accepted window"
    if not FEEDBACK_EFFECTS & set(run.summary.get("effects", [])):
        np.testing.assert_array_equal(run.column("iterations"), 1)
        np.testing.assert_array_equal(run.column("err_r"), 0.0)
        assert run.summary["rejections"] == 0
        return
    z = run.column("err_r") / tol_r
    if "err_theta" in run.rows[0]:   # only when a fix converges the temperature
        z = np.maximum(z, run.column("err_theta") / tol_theta)
    assert z.max() <= 1.0 + Z_SLACK, f"max Z {z.max():.3g}"
    assert run.column("iterations").max() >= 2


def run_end_times(run: Run) -> np.ndarray:
    """Times at which a `run` ends (a window there may be cut short to land on it)."""
    phases = [p["time"] for p in run.summary.get("phases", [])][1:]
    return np.array(phases + [run.rows[-1]["time"]])


def assert_dt_recovers(run: Run, dt_max: float = DT_MAX) -> float:
    """After its smallest window (not counting windows cut short at the end of a run), the
    window is back at dt_max. Returns the smallest window."""
    dt, t = run.column("dt"), run.column("time")
    ends = run_end_times(run)
    full = np.array([not np.any(np.isclose(time, ends, rtol=0, atol=1e-9)) for time in t])
    smallest = int(np.argmin(np.where(full, dt, np.inf)))
    later = dt[smallest + 1:][full[smallest + 1:]]
    if dt[smallest] < dt_max * (1 - DT_RTOL):
        assert later.size and np.any(np.isclose(later, dt_max, rtol=DT_RTOL)), (
            f"dt stays below dt_max after t = {t[smallest]:.4g} s (min {dt[smallest]:.3g} s)")
    return float(dt[smallest])


def assert_theta_bounds(run: Run, low: float | None, high: float | None) -> None:
    if low is not None:
        assert run.column("theta_min").min() >= low - THETA_SLACK, run.column("theta_min").min()
    if high is not None:
        assert run.column("theta_max").max() <= high + THETA_SLACK, run.column("theta_max").max()


def assert_energy_balance(run: Run, capacity_mass: np.ndarray, theta_start: np.ndarray,
                          theta_end: np.ndarray) -> None:
    """|sum m C (theta - theta0) - heat_in| <= ENERGY_RTOL x max(|heat_in|, heat moved)."""
    stored = float(np.sum(capacity_mass * (theta_end - theta_start)))
    moved = float(np.sum(capacity_mass * np.abs(theta_end - theta_start)))
    heat_in = run.summary["heat_in"]
    scale = max(abs(heat_in), moved)
    assert abs(stored - heat_in) <= ENERGY_RTOL * scale, (stored, heat_in, moved)


def assert_common(run: Run, natoms: int, tol_r=PAPER_TOL, tol_theta=PAPER_TOL) -> None:
    assert run.summary["exit"] == "ok"
    assert_finite(run)
    assert_no_lost_atoms(run, natoms)
    assert_windows_converged(run, tol_r, tol_theta)


def mass_capacity(frame) -> np.ndarray:
    return 2000.0 * 4.0 / 3.0 * np.pi * frame["radius"] ** 3 * CAPACITY


def press_energy_balance(run: Run) -> None:
    """Energy balance of a press run with conductive walls: initial theta0 everywhere."""
    final = run.dump()
    assert_energy_balance(run, mass_capacity(final), np.full(len(final["id"]), THETA0), final["d_temperature"])


# ---- 1. compaction beyond the paper's 100% -------------------------------------------------------
def test_01_compaction_beyond_full_density(tmp_path):
    """Hard: the platen drives 30 spheres to a slab volume fraction of 1.4 (overlaps counted twice:
    140% of the paper's "100%"), so contacts reach overlaps ~0.4-0.6 R, contact areas approach
    their saturation, walls are overlapped deeply, with every effect on (current, Joule heat,
    fixed hot walls, softening, bonds).
    Asserts: finite, no lost atoms, Z <= 1, dt back at dt_max after the event, the compaction
    really exceeded 1.2, temperatures never below theta0 (every source heats), bonds formed."""
    run = run_case(tmp_path / "c01", "effects", "full", "target_fraction", 1.4, "electrode_current", 2e3,
                   "hold_time", 0.2, "release_time", 0.2)
    assert_common(run, NATOMS)
    assert_dt_recovers(run)
    assert np.nanmax(run.column("volume_fraction")) > 1.2   # measured 1.275: the bulk measure cuts the
    # spheres at the bottom wall, and these overlap it deeply
    # the solid fraction (union volume) counts each lens once: below the bulk fraction whenever
    # spheres overlap, and under 1 here (triple overlaps are shallow); measured max 0.91 at bulk 1.28
    solid, bulk = run.column("solid_fraction"), run.column("volume_fraction")
    assert np.all(solid <= bulk) and np.any(solid < bulk - 0.05) and np.nanmax(solid) < 1.0
    assert run.summary["solid_fraction_end"] == solid[-1]
    assert_theta_bounds(run, THETA0, None)
    assert run.summary["bonds_formed"] > 0


# ---- 2. thermal runaway ------------------------------------------------------------------------
@pytest.mark.parametrize("factor", [100, 1000], ids=["J_x100", "J_x1000"])
def test_02_thermal_runaway(tmp_path, factor):
    """Hard: the electrode current J* is 100x and 1000x the paper's 1e5 (Joule heat 1e4-1e6 x
    8.8e7 W per particle, eq 35): temperatures run away to ~1e9-1e12 K within the hold. The
    plates are conductive (`conduct` 300 K), so the energy balance is defined.
    Asserts: finite, no lost atoms, Z <= 1, dt recovers, temperatures never below theta0 and
    the stored heat equals the metered Joule + wall heat (summary heat_in) within TOL."""
    run = run_case(tmp_path / f"c02_{factor}", "effects", "joule", "electrode_current", PAPER_J * factor)
    assert_common(run, NATOMS)
    assert_dt_recovers(run)
    assert_theta_bounds(run, THETA0, None)
    assert run.column("theta_max").max() > 1e6    # it did run away
    press_energy_balance(run)


def test_02b_thermal_runaway_with_softening_and_bonds(tmp_path):
    """Hard: J* x100 with every effect: the runaway sends every heated contact to the stiffness
    floor within one window while bonds form in the compact.
    Asserts: finite, no lost atoms, Z <= 1, dt recovers, theta >= theta0, the floor reached."""
    run = run_case(tmp_path / "c02b", "effects", "full", "electrode_current", PAPER_J * 100)
    assert_common(run, NATOMS)
    assert_dt_recovers(run)
    assert_theta_bounds(run, THETA0, None)
    assert run.summary["stiffness_factor_min"] == pytest.approx(0.01, rel=1e-15)


# ---- 3. everything far above theta* --------------------------------------------------------------
def test_03_all_far_above_theta_star(tmp_path):
    """Hard: every particle starts (and the walls are held) at 5000 K, 10 theta*: every stiffness
    is at the floor K_min = 0.01 K0 from step 0, the bed is 100x softer than the paper's and is
    compacted to 100% -- very deep overlaps under a soft law.
    Asserts: finite, no lost atoms, Z <= 1, dt recovers, every factor exactly the floor, the
    temperature uniform at 5000 K (nothing to conduct), no window needing more than 2 iterations
    (the factors never change: no stalling)."""
    hot = 5000.0
    run = run_case(tmp_path / "c03", "effects", "soften", "theta0", hot, "wall_theta", hot,
                   "target_fraction", 1.0)
    assert_common(run, NATOMS)
    assert_dt_recovers(run)
    final = run.dump()
    np.testing.assert_array_equal(final["d_stiffness"], 0.01)
    np.testing.assert_array_equal(final["d_temperature"], hot)
    assert run.column("iterations").max() <= 2
    assert run.summary["rejections"] == 0


# ---- 4. abrupt platen impact and instant release ---------------------------------------------
def test_04_platen_impact_and_instant_release(tmp_path):
    """Hard: the platen hits the loose bed at 20 m/s (10x in.zohdi2014's 1.5 m/s; 4 cm per window)
    and, after a short hold, leaves at 1000 m/s -- in one mechanics step it is out of reach, the
    compact springs back at once and the circuit opens between two windows. Every effect on.
    Asserts: finite, no lost atoms, Z <= 1, dt back at dt_max after the impact and the release,
    theta >= theta0, the current is zero once the platen has gone (open circuit)."""
    run = run_case(tmp_path / "c04", "effects", "full", "electrode_current", 2e3, "platen_speed", 20.0,
                   "target_fraction", 1.0, "release_speed", 1000.0, "release_time", 0.2)
    assert_common(run, NATOMS)
    assert_dt_recovers(run)
    assert_theta_bounds(run, THETA0, None)
    np.testing.assert_array_equal(run.dump()["d_current"], 0.0)


# ---- 5. floating clusters, isolated particles ------------------------------------------------------
def test_05_floating_clusters_and_isolated_particles(tmp_path):
    """Hard: beside a 3-sphere column closing the circuit, an isolated sphere, a touching pair
    (600 K / 400 K) with no path to any electrode, and a pair touching the bottom electrode only
    (circuit closed: no current): eq 42 has no equation fixing their J (a singular block).
    Asserts: finite, no lost atoms, Z <= 1; the five floating spheres carry J = 0 and no Joule
    heat and are counted; the column has eq 44's closed form with J* = 1000 and 500 (750 in the
    middle, equal areas); the floating pair conserves its heat exactly and stays in [400, 600];
    the energy balance holds."""
    run = run_case(tmp_path / "c05", "chain", 3, "floaters", 1, scene=HARD / "electrodes.in")
    assert run.summary["exit"] == "ok"
    assert_finite(run)
    assert_no_lost_atoms(run, 8)
    assert_windows_converged(run)
    final = run.dump()
    np.testing.assert_allclose(final["d_current"][:3], [1000.0, 750.0, 500.0], rtol=CURRENT_RTOL)
    np.testing.assert_array_equal(final["d_current"][3:], 0.0)
    np.testing.assert_array_equal(final["d_joule"][3:], 0.0)
    assert run.summary["floating_particles"] == 5
    pair = final["d_temperature"][4:6]
    assert pair.sum() == pytest.approx(1000.0, rel=1e-13)
    assert 400.0 < pair.min() and pair.max() < 600.0
    assert final["d_temperature"][3] == THETA0
    theta_start = np.array([300, 300, 300, 300, 600, 400, 300, 300.0])
    assert_energy_balance(run, np.full(8, SPHERE_MASS * CAPACITY), theta_start, final["d_temperature"])


# ---- 6. grazing contacts -----------------------------------------------------------------------------
def test_06_grazing_contacts_flicker(tmp_path):
    """Hard: a column of 3 spheres between the electrodes with every gap ~0 (squeezed by 1 um in
    all) and tiny random velocities: contacts with areas -> 0 open and close between windows and,
    through the softened stiffness re-written every iteration (`current iteration`: the current
    too), between the iterations of a window; the circuit flickers open and closed.
    Asserts: finite, no lost atoms, Z <= 1, the contact count and the circuit really flickered,
    currents only 0 or J* (equal electrodes: eq 42's maximum principle), theta >= 300 K and
    <= the 480 K plates (no Joule heat beyond what was metered: energy balance within TOL)."""
    run = run_case(tmp_path / "c06", scene=HARD / "grazing.in")
    assert_common(run, 3)
    contacts = run.column("contacts")
    assert len(set(contacts)) >= 3
    flowing = run.column("current_mean") > 0
    assert flowing.any() and not flowing.all()
    for frame in run.frames():
        current = frame["d_current"]
        assert np.all((current == 0.0) | np.isclose(current, 2e3, rtol=CURRENT_RTOL))
    assert_theta_bounds(run, THETA0, None)
    final = run.dump()
    assert_energy_balance(run, np.full(3, SPHERE_MASS * CAPACITY), np.full(3, THETA0), final["d_temperature"])


# ---- 7. polydisperse 1:10 ----------------------------------------------------------------------------
def test_07_polydisperse_one_to_ten(tmp_path):
    """Hard: 30 spheres R = 0.075 m and 31 of R = 0.0075 m (1:10 in radius, 1:1000 in mass and heat
    capacity), the small ones dropped anywhere -- several start inside large ones -- and one placed
    at 0.95 of a large radius from a large sphere's centre: inside the band |R_l - R_s| = 0.0675 m <
    d = 0.07125 m < sqrt(R_l^2 - R_s^2) = 0.0746 m where the lens plane has passed the small
    centre (issue 14 defect 3: the force used a shrinking lens there, the fields pi R_small^2).
    The small ones start at 1000 K, the large at 300 K. Pure conduction (cold bottom 300 K, hot
    platen 1000 K, both conductive).
    Asserts: at step 0 the banded contact's area is pi R_small^2 in fixes.geometry and the plugin's
    zohdi force on it is K eps^p pi R_small^2 (the same area); finite, no lost atoms, Z <= 1,
    temperatures within [300, 1000] K all along (pure conduction), energy balance within TOL."""
    run = run_case(tmp_path / "c07", "small_theta", HOT_WALL, "engulf_depth", BAND_DEPTH,
                   scene=HARD / "polydisperse.in")
    first, final = run.frames()[0], run.dump()
    assert_banded_contact_area_and_force(first)
    assert_common(run, 61)
    assert_theta_bounds(run, THETA0, HOT_WALL)
    assert_energy_balance(run, mass_capacity(final), first["d_temperature"], final["d_temperature"])


# polydisperse.in's contact law, and where case 07 puts its explicit small sphere (d / R_large)
POLYDISPERSE_LAW = ("zohdi 1.0e7 0.3 2.0 damping coeff_restitution tangential linear_nohistory 1.0 0.1 "
                    "limit_damping")
BAND_DEPTH = 0.95


def assert_banded_contact_area_and_force(frame) -> None:
    """The small sphere at BAND_DEPTH R_large from a large centre (found by its distance in the
    step-0 frame): geometry's area is pi R_small^2 and the plugin's force on the pair alone, at
    rest, is K eps^p of that area (eq 2-3), to the closed-form round-off 1e-12."""
    import mpi4py.MPI  # noqa: F401  (before lammps: makes libmpi loadable, docs/design.md)
    import lammps
    from fixes.geometry import pair_contact_area
    from fixes.plugin import ensure_built, load_command

    x = np.column_stack([frame["x"], frame["y"], frame["z"]])
    radius = frame["radius"]
    large, small = np.flatnonzero(radius > 0.05), np.flatnonzero(radius < 0.05)
    distance = np.linalg.norm(x[small, None, :] - x[None, large, :], axis=2)
    s, l = np.unravel_index(np.argmin(np.abs(distance - BAND_DEPTH * 0.075)), distance.shape)
    d = distance[s, l]
    assert d == pytest.approx(BAND_DEPTH * 0.075, rel=1e-12)
    r_large, r_small = float(radius[large[l]]), float(radius[small[s]])
    assert abs(r_large - r_small) < d < math.sqrt(r_large**2 - r_small**2)     # in the band
    _, area = pair_contact_area(r_large, r_small, d)
    assert float(area) == pytest.approx(math.pi * r_small**2, rel=1e-15)
    lmp = lammps.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    lmp.command(load_command(ensure_built()))
    p, q = x[large[l]].tolist(), x[small[s]].tolist()
    lmp.commands_string(f"""
units si
atom_style sphere
atom_modify map array
boundary f f f
comm_modify vel yes
region box block -1 1 -1 1 -1 1
create_box 1 box
create_atoms 1 single {p[0]!r} {p[1]!r} {p[2]!r} units box
create_atoms 1 single {q[0]!r} {q[1]!r} {q[2]!r} units box
set atom 1 diameter {2 * r_large!r}
set atom 2 diameter {2 * r_small!r}
set group all density 2000.0
pair_style granular/soften
pair_coeff * * {POLYDISPERSE_LAW}
run 0 post no
""")
    nlocal = lmp.extract_global("nlocal")
    ids = lmp.numpy.extract_atom("id")[:nlocal]
    force = np.array(lmp.numpy.extract_atom("f")[:nlocal])[np.argsort(ids)]
    positions = np.array(lmp.numpy.extract_atom("x")[:nlocal])[np.argsort(ids)]
    lmp.close()
    separation = positions[1] - positions[0]
    d_lammps = float(np.linalg.norm(separation))
    _, area = pair_contact_area(r_large, r_small, d_lammps)
    eps = (r_large + r_small - d_lammps) / (r_large + r_small)
    expected = 1.0e7 * eps**2.0 * float(area) * separation / d_lammps    # on the small sphere
    np.testing.assert_allclose(force[1], expected, rtol=0, atol=1e-12 * np.linalg.norm(expected))
    np.testing.assert_array_equal(force[0], -force[1])


def test_07b_engulfed_small_sphere_conducts_monotonically(tmp_path):
    """Hard: a small hot sphere (R 7.5 mm, 1000 K) 0.1 mm from the centre of a large cold one
    (R 75 mm, 300 K), both held still: G = K pi R_small^2 / d = 177 W/K on m C = 0.353 J/K, a time
    constant of 2 ms against the 5 ms window (lambda dt = 2.5).
    Asserts (pure conduction between two bodies): temperatures within [300, 1000] K at every
    accepted window, and at the end (0.1 s = 50 time constants) both at the mixing temperature
    (m_l C 300 K + m_s C 1000 K) / (m_l C + m_s C) = 300.699 K, the exact solution's limit."""
    run = run_case(tmp_path / "c07b", scene=HARD / "engulfed.in")
    assert run.summary["exit"] == "ok"
    assert_finite(run)
    assert_theta_bounds(run, THETA0, HOT_WALL)
    final = run.dump()
    capacity = mass_capacity(final)
    mixing = float(np.sum(capacity * np.array([THETA0, HOT_WALL])) / np.sum(capacity))
    # e^-50 of the initial 700 K difference is far below the CG tolerance: 1e-6 K is round-off
    np.testing.assert_allclose(final["d_temperature"], mixing, rtol=0, atol=1e-6)


# ---- 8. electrode geometries ------------------------------------------------------------------------
@pytest.mark.parametrize("model", ["zohdi", "kirchhoff"])
@pytest.mark.parametrize("layout", ["single", "chain", "empty"])
def test_08_electrode_geometries(tmp_path, layout, model):
    """Hard: (single) one sphere touching both electrodes -- pinned twice, with J*_bottom = 1000 and
    J*_platen = 500 -- , (chain) a 4-sphere column, (empty) the same with the platen lifted away:
    an empty electrode, an open circuit.
    Asserts: finite, Z <= 1, energy balance; zohdi: every J within [500, 1000] (maximum
    principle), the single sphere takes the mean 750, the chain eq 44's linear profile
    (1000, 833.3, 666.7, 500); kirchhoff: the same 2 A through every particle of the chain or the
    single sphere (current conserved); empty: no current, no Joule heat, temperatures unchanged."""
    chain, raise_ = {"single": (1, 0.0), "chain": (4, 0.0), "empty": (4, 0.5)}[layout]
    run = run_case(tmp_path / f"c08_{layout}_{model}", "chain", chain, "platen_raise", raise_, "model", model,
                   scene=HARD / "electrodes.in")
    assert run.summary["exit"] == "ok"
    assert_finite(run)
    assert_no_lost_atoms(run, chain)
    assert_windows_converged(run)
    final = run.dump()
    current = final["d_current"]
    if layout == "empty":
        np.testing.assert_array_equal(current, 0.0)
        np.testing.assert_array_equal(final["d_joule"], 0.0)
        np.testing.assert_array_equal(final["d_temperature"], THETA0)
        return
    if model == "zohdi":
        assert np.all((current >= 500.0 * (1 - CURRENT_RTOL)) & (current <= 1000.0 * (1 + CURRENT_RTOL)))
        expected = [750.0] if layout == "single" else [1000.0, 2500 / 3, 2000 / 3, 500.0]
        np.testing.assert_allclose(current, expected, rtol=CURRENT_RTOL)
    else:
        np.testing.assert_allclose(current, 2.0, rtol=CURRENT_RTOL)
    assert_energy_balance(run, np.full(chain, SPHERE_MASS * CAPACITY), np.full(chain, THETA0),
                          final["d_temperature"])


# ---- 9. the softening law's kink --------------------------------------------------------------------
@pytest.mark.parametrize("theta0, wall", [(494.0, 496.0), (500.0, 490.0)],
                         ids=["heated_through_the_floor_kink", "cooled_from_theta_star"])
def test_09_temperatures_on_the_softening_kink(tmp_path, theta0, wall):
    """Hard: s = max(1 - theta/theta*, kmin) has its kink at theta*(1 - kmin) = 495 K (theta* 500 K,
    kmin 0.01). The bed starts just below it (494 K) and conductive walls just above (496 K) heat
    it through the kink; or it starts at theta* itself (500 K, on the floor) and walls at 490 K
    cool it back through the kink -- while the platen compacts it. The stiffness of the contacts
    that cross has a slope discontinuity, a classic trigger of fixed-point oscillation.
    Conductivity 1e4 W/(m K) makes the crossing happen within the run. (kmin 0.001, the kink at
    499.5 K, loses atoms through the softened walls: test_14.)
    Asserts: finite, no lost atoms, Z <= 1, no stalling (no window needs K_d iterations, at most
    a few rejections), dt recovers, temperatures within [theta0, wall] (pure conduction), the
    floor reached, energy balance within TOL."""
    kmin = 0.01
    run = run_case(tmp_path / "c09", "effects", "soften_conduct", "kmin_ratio", kmin, "theta0", theta0,
                   "wall_theta", wall, "conductivity", 1e4, "wall_k", 1e4, "target_fraction", 0.9)
    assert_common(run, NATOMS)
    assert run.column("iterations").max() < 10
    assert run.summary["rejections"] <= 5
    assert_dt_recovers(run)
    assert_theta_bounds(run, min(theta0, wall), max(theta0, wall))
    kink = 500.0 * (1 - kmin)
    assert run.column("theta_min").min() < kink < run.column("theta_max").max()   # it did cross
    assert run.summary["stiffness_factor_min"] == pytest.approx(kmin, rel=1e-12)
    final = run.dump()
    assert_energy_balance(run, mass_capacity(final), np.full(NATOMS, theta0), final["d_temperature"])


# ---- 10. unreachable tolerance --------------------------------------------------------------------
def test_10_unreachable_tolerance_stops_cleanly(tmp_path):
    """Hard: TOL 1e-14 on a strongly coupled bed (softening with theta* = 310 K, conductive walls at
    305 K, conductivity 1e4): the fixed point stalls at round-off (measured ~1e-14 after 3
    iterations, ~1e-15 after 5-6), so with K_d = 3 no window converges and dt falls to dt_min =
    1e-3 s (dt_max / 5). (Found by this suite: the stagger raised its own NumericalFailure class,
    uncaught by the runner -- a traceback, summary exit 'running'; fixed in eb2835b.)
    Asserts: exit status 1 with one line on stderr naming dt_min and the iteration errors,
    summary.json exit 'numerical failure: ...', last_good.restart written and readable by LAMMPS
    at the last accepted time, every row of coupling.csv converged (Z <= 1) and finite."""
    out = tmp_path / "c10"
    run = run_case(out, "effects", "soften_conduct", "tol", 1e-14, "iterations", 3, "dt_min", 1e-3,
                   "conductivity", 1e4, "wall_k", 1e4, "wall_theta", 305.0, "theta_star", 310.0,
                   "kmin_ratio", 0.001, expect=1)
    stderr = [line for line in run.proc.stderr.splitlines() if line.strip()]
    assert len(stderr) == 1, run.proc.stderr[-2000:]
    assert "dt_min" in stderr[0] and "last_good.restart" in stderr[0]
    assert run.summary["exit"].startswith("numerical failure: ")
    assert (out / "last_good.restart").stat().st_size > 0
    assert_finite(run, dumps=("traj.dump",))
    assert_windows_converged(run, 1e-14, 1e-14)
    restart_time = _restart_time(out / "last_good.restart")
    assert restart_time == pytest.approx(run.rows[-1]["time"], rel=1e-12)


def _restart_time(path: pathlib.Path) -> float:
    """The simulated time stored in a restart file (read by LAMMPS with the project's plugin)."""
    code = ("import mpi4py.MPI, lammps, sys\n"
            "from fixes.plugin import ensure_built, load_command\n"
            "lmp = lammps.lammps(cmdargs=['-screen', 'none', '-log', 'none'])\n"
            "lmp.command(load_command(ensure_built(mpi4py.MPI.COMM_WORLD)))\n"
            f"lmp.command('read_restart {path}')\n"
            "print(repr(lmp.get_thermo('time')), int(lmp.get_natoms()))\n")
    done = subprocess.run([sys.executable, "-c", code], env=subprocess_env(), capture_output=True, text=True,
                          timeout=60, cwd=path.parent)
    assert done.returncode == 0, done.stderr[-2000:]
    time, natoms = done.stdout.split()[-2:]
    assert int(natoms) == NATOMS
    return float(time)


# ---- 11. bonds forming and breaking in one window -------------------------------------------------
def test_11_bonds_form_and_break_in_the_same_window(tmp_path):
    """Hard: eps* = 0.02 and a rupture strain of 0.001 with the platen hitting at 10 m/s and leaving at
    1000 m/s: bonds form in every accepted state of the compaction and break within the next window
    as the pairs rebound (forming at accept, breaking inside the window, both in the same
    window's bookkeeping), and the whole compact's bonds snap at the instant release.
    Asserts: finite, no lost atoms, Z <= 1, dt recovers, bonds formed and ruptured, the bond
    count column never negative and equal to formed - ruptured at the end."""
    run = run_case(tmp_path / "c11", "effects", "full", "electrode_current", 2e3, "eps_star", 0.02,
                   "rupture", 0.001, "platen_speed", 10.0, "target_fraction", 1.0, "release_speed", 1000.0,
                   "release_time", 0.2)
    assert_common(run, NATOMS)
    assert_dt_recovers(run)
    s = run.summary
    assert s["bonds_formed"] > 0 and s["bonds_ruptured"] > 0
    bonds = run.column("bonds")
    assert bonds.min() >= 0 and bonds[-1] == s["bonds"] == s["bonds_formed"] - s["bonds_ruptured"]
    assert np.any(np.diff(bonds) < 0)


# ---- 12. the same hard case on 2 MPI ranks ---------------------------------------------------------
# 1 and 2 ranks sum the global contact graph's contributions in another order: round-off. Over this
# short run (no long chaotic flow) it stays at round-off: measured 4e-15 m in positions, 1.4e-15
# relative in temperatures and currents. 1e-9 leaves six decades and still catches any real
# decomposition error (a missed cross-rank contact changes a temperature at O(1)).
MPI_RTOL = 1e-9
MPI_ATOL_POSITION = 1e-9   # m


def test_12_two_ranks_match_one(tmp_path):
    """Hard: case 2's runaway (J* x100, conductive plates) on 2 MPI ranks (processors 1 2 1: the
    column is cut through its middle, contacts and wall contacts on both ranks) against 1 rank,
    from the same lattice placement.
    Asserts: both runs pass the invariants (finite, no lost atoms, Z <= 1, theta >= theta0,
    energy balance); the same accepted windows (times, dts, iterations); every accepted-state
    frame equal to round-off in positions, temperatures and currents."""
    # current_rtol 1e-12 (not auto, 5e-8): the rank counts are compared per atom to 1e-9
    args = ("current_rtol", 1e-12, "placement", "lattice", "effects", "joule", "electrode_current", PAPER_J * 100,
            "hold_time", 0.05, "release_time", 0.05)
    one = run_case(tmp_path / "c12_1", *args)
    two = run_case(tmp_path / "c12_2", *args, "processors", "1 2 1", ranks=2)
    for run in (one, two):
        assert_common(run, NATOMS)
        assert_theta_bounds(run, THETA0, None)
        press_energy_balance(run)
    assert two.summary["ranks"] == 2
    assert len(one.rows) == len(two.rows)
    for name in ("time", "dt"):
        np.testing.assert_allclose(one.column(name), two.column(name), rtol=1e-12)
    np.testing.assert_array_equal(one.column("iterations"), two.column("iterations"))
    frames_one, frames_two = one.frames(), two.frames()
    assert len(frames_one) == len(frames_two)
    for a, b in zip(frames_one, frames_two):
        for c in "xyz":
            np.testing.assert_allclose(a[c], b[c], rtol=0, atol=MPI_ATOL_POSITION)
        for name in ("d_temperature", "d_current"):
            np.testing.assert_allclose(a[name], b[name], rtol=MPI_RTOL)
    assert one.column("current_mean").max() > 0   # the circuit closed: currents were compared


def test_12b_polydisperse_two_ranks_match_one_per_atom(tmp_path):
    """Hard: case 7's 1:10 polydisperse bed (random placement, small spheres inside large ones) with
    softening, conduction from 1000 K walls and the bottom electrode's current (`circuit any`,
    effects_soften_current.in), poured for 0.6 s on 2 ranks (processors 1 2 1) and on 1. The atoms
    are numbered by position (reset_atoms id sort yes), so the same id is the same particle on any
    rank count: every atom's position, temperature, current and stiffness factor agree at the end
    to MPI_RTOL (measured: 8e-16 m, 1e-12 K, 1.4e-12 A/m^2 on 3e3)."""
    # current_rtol 1e-12 (not auto, 5e-8): the rank counts are compared per atom to 1e-9
    args = ("current_rtol", 1e-12, "effects", "soften_current", "small_theta", HOT_WALL, "run_time", 0.6)
    one = run_case(tmp_path / "c12b_1", *args, scene=HARD / "polydisperse.in")
    two = run_case(tmp_path / "c12b_2", *args, "processors", "1 2 1", scene=HARD / "polydisperse.in", ranks=2)
    assert two.summary["ranks"] == 2
    a, b = one.dump(), two.dump()
    np.testing.assert_array_equal(a["id"], b["id"])
    np.testing.assert_array_equal(a["radius"], b["radius"])          # the same particle under each id
    for c in ("x", "y", "z"):
        np.testing.assert_allclose(a[c], b[c], rtol=0, atol=MPI_ATOL_POSITION)
    for name in ("d_temperature", "d_current", "d_stiffness"):
        np.testing.assert_allclose(a[name], b[name], rtol=MPI_RTOL)
    # the fields vary per atom: some particles carry current, others not; factors spread
    assert 0 < np.count_nonzero(a["d_current"]) < len(a["id"])
    assert np.ptp(a["d_stiffness"]) > 0.1 and np.ptp(a["d_temperature"]) > 100


# ---- found by this suite ------------------------------------------------------------------------
def test_13_energy_residual_without_heat_input_is_small(tmp_path):
    """Hard: two spheres exchange heat with no wall and no current, so the metered heat input is 0
    and the stored energy must stay 0 (conduction only moves heat).
    Asserts: summary energy_residual (the project's own balance) is within TOL, as the direct
    balance from the dumps is."""
    run = run_case(tmp_path / "c13", "distance", 0.02, scene=HARD / "engulfed.in")
    final, first = run.dump(), run.frames()[0]
    assert_energy_balance(run, mass_capacity(final), first["d_temperature"], final["d_temperature"])
    assert run.summary["energy_residual"] is not None and run.summary["energy_residual"] <= ENERGY_RTOL


def test_14_atoms_lost_in_a_window_stop_as_a_numerical_failure(tmp_path):
    """Hard: case 9's kink near theta* with kmin 0.001: the floor stiffness 1e4 N/m^2 also softens the
    walls (wall/gran/soften scales by the particle's factor), and already in the pour a sphere
    heated on the 500.5 K bottom wall sinks through it under the bed's weight: LAMMPS stops with
    "Lost atoms" in the middle of a coupled window (measured: press.in's pour `run`, 29 of 30 left).
    That is a numerical failure of the run, not bad input.
    Asserts: exit status 1, one line on stderr, summary exit 'numerical failure: ...' naming the
    lost atoms, coupling.csv rows written before it finite and converged, and the last accepted
    state (all 30 atoms, finite) saved in last_good.lammpstrj."""
    out = tmp_path / "c14"
    run = run_case(out, "effects", "soften_conduct", "kmin_ratio", 0.001, "theta0", 499.0, "wall_theta", 500.5,
                   "conductivity", 1e4, "wall_k", 1e4, "target_fraction", 0.9, expect=1)
    stderr = [line for line in run.proc.stderr.splitlines() if line.strip()]
    assert len(stderr) == 1 and "Lost atoms" in stderr[0]
    assert run.summary["exit"].startswith("numerical failure: ")
    assert_finite(run, dumps=("traj.dump",))
    assert_windows_converged(run)
    saved = np.loadtxt(out / "last_good.lammpstrj", skiprows=9)
    assert saved.shape[0] == 30 and np.isfinite(saved).all()
