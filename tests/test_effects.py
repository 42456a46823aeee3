"""Only the effects a scene calls for are simulated (issue 7).

The four small scenes of lammps_inputs/ (in.pour, in.conduction, in.joule, in.mixture) run
through ``sinter run`` as a user runs them, reduced to N = 150 in a 0.8 x 0.8 m cross-section
(the paper's bed depth: 234 particles per m^2 against its 250), and shortened (pour 1 s,
platen at 3 m/s, hold 0.5 s): each run takes 1-3 s. Checked against the scenes' outputs:
summary.json ``effects`` and ``timings``, the dump headers, log.lammps, stdout notes, and the
fields against conservation laws (energy, Kirchhoff's current law) and closed forms (eq 42 with
equal electrodes). Impossible combinations of effects stop before step 0 with
``SCRIPT:LINE: message`` and exit status 2.
"""
from __future__ import annotations

import csv
import json
import pathlib
import re

import numpy as np
import pytest
from scipy.spatial import cKDTree

from conftest import run_sinter

REPO = pathlib.Path(__file__).resolve().parents[1]
INPUTS = REPO / "lammps_inputs"

# current_rtol 1e-12 (not the default auto, 1e-4 TOL = 5e-8): the scenes' currents are checked
# against closed forms and Kirchhoff's law to 1e-9, so the CG's error must be far below that
REDUCED = ["-var", "N", "150", "-var", "box_half_width", "0.4", "-var", "pour_time", "1.0",
           "-var", "platen_speed", "3.0", "-var", "hold_time", "0.5", "-var", "current_rtol", "1e-12"]
N_REDUCED = 150

SCENE_EFFECTS = {
    "pour": [],
    "conduction": ["conduction"],
    "joule": ["current", "joule_heating", "conduction"],
    "mixture": ["current", "joule_heating", "conduction"],
}
# every per-atom field a sinter fix can create, and which of them each scene must have
ALL_FIELDS = {"d_temperature", "d_current", "d_joule", "d_potential", "d_stiffness"}
SCENE_FIELDS = {
    "pour": set(),
    "conduction": {"d_temperature"},
    "joule": {"d_temperature", "d_current", "d_joule"},
    "mixture": {"d_temperature", "d_current", "d_joule", "d_potential"},
}

# The scenes' own parameters (lammps_inputs/in.*, scene_effects_conduction.in)
INITIAL_TEMPERATURE = 300.0     # K, every scene
PLATEN_TEMPERATURE = 1000.0     # K, in.conduction
ELECTRODE_CURRENT = 2.0e3       # J*, in.joule
PLATE_VOLTAGE = 100.0           # V, in.mixture
SIGMA = {1: 1.0e3, 2: 1.0e-8}   # S/m per type, in.mixture
BOX_LO_X = -1.0                 # m, the bottom electrode plane

# Energy balance of the thermal fix (summary energy_residual): the trapezoidal rule conserves
# sum m C (theta - theta0) = metered heat exactly up to the solver (CG rtol 1e-12) and round-off
# over ~400 windows; measured ~1e-11 to 2e-13. 1e-8 keeps three decades of margin.
ENERGY_RESIDUAL_MAX = 1e-8
# Eq 42 with the same J* on both electrodes: every particle of the closed circuit takes J*
# exactly (a weighted average of equal values); CG at rtol 1e-12 leaves ~1e-12 relative.
EQUAL_ELECTRODE_RTOL = 1e-9
# Load sharing: an insulator-metal contact conducts like sigma_ij = 2e-8 S/m against 1e3 S/m,
# 11 decades; the insulating particles' mean current is measured ~3e-11 of the metal's.
# The acceptance line is 1e-6.
INSULATOR_CURRENT_RATIO_MAX = 1e-6
# Kirchhoff's current law from the dumped potentials (printed with 17 digits): the solve's
# residual ||b - A u|| <= 1e-12 ||b|| (b = anode conductances x 1 V) bounds each particle's
# imbalance; recomputing the conductances from the dumped positions adds round-off. Measured
# < 1e-12 of the total current; 1e-9 leaves three decades.
KIRCHHOFF_IMBALANCE_RTOL = 1e-9


def _run(name: str, out: pathlib.Path, *extra: str, quiet: bool = False):
    args = [*REDUCED, *extra, "--out", out] + (["--quiet"] if quiet else [])
    return run_sinter(INPUTS / f"in.{name}", *args, cwd=REPO, timeout=300)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """Run each scene once (on first use); returns (completed process, run folder, summary)."""
    done = {}

    def get(name: str):
        if name not in done:
            out = tmp_path_factory.mktemp(name)
            completed = _run(name, out)
            assert completed.returncode == 0, completed.stdout[-3000:] + completed.stderr
            summary = json.loads((out / "summary.json").read_text())
            done[name] = (completed, out, summary)
        return done[name]

    return get


def _dump_columns(path: pathlib.Path) -> list[str]:
    header = next(line for line in path.read_text().splitlines() if line.startswith("ITEM: ATOMS"))
    return header.split()[2:]


def _read_dump(path: pathlib.Path) -> dict[str, np.ndarray]:
    lines = path.read_text().splitlines()
    at = next(k for k, line in enumerate(lines) if line.startswith("ITEM: ATOMS"))
    names = lines[at].split()[2:]
    table = np.loadtxt(lines[at + 1:], ndmin=2)
    return {name: table[:, k] for k, name in enumerate(names)}


def _trajectory(out: pathlib.Path) -> pathlib.Path:
    (dump,) = out.glob("dump.*.lammpstrj")   # each scene writes one trajectory, dump.NAME.lammpstrj
    return dump


# ---- each scene lists exactly its effects ------------------------------------------------


@pytest.mark.parametrize("name", list(SCENE_EFFECTS))
def test_scene_lists_exactly_its_effects(scene, name):
    _, out, summary = scene(name)
    assert summary["exit"] == "ok"
    assert summary["effects"] == SCENE_EFFECTS[name]
    assert (out / "coupling.csv").exists() == bool(SCENE_EFFECTS[name])


@pytest.mark.parametrize("name", list(SCENE_EFFECTS))
def test_dump_header_has_only_the_fields_of_active_effects(scene, name):
    _, out, _ = scene(name)
    for dump in [_trajectory(out), *out.glob("snapshot.end_*.lammpstrj")]:
        columns = set(_dump_columns(dump))
        assert columns & ALL_FIELDS <= SCENE_FIELDS[name], dump.name
    # the fields the scene does not dump do not exist at all: the fix property/atom lines
    # the coupler sent to LAMMPS (echoed in log.lammps) declare exactly the scene's fields
    log = (out / "log.lammps").read_text()
    declared = set(re.findall(r"\bd_\w+", " ".join(
        line for line in log.splitlines() if "property/atom" in line and line.startswith("fix"))))
    assert declared == SCENE_FIELDS[name]


@pytest.mark.parametrize("name", list(SCENE_EFFECTS))
def test_timings_only_for_the_fixes_present(scene, name):
    _, _, summary = scene(name)
    timings = summary["timings"]
    if not SCENE_EFFECTS[name]:
        assert timings == {}
        return
    assert ("electric" in timings) == ("current" in SCENE_EFFECTS[name])
    assert ("thermal" in timings) == ("conduction" in SCENE_EFFECTS[name])
    assert "soften" not in timings and "bond" not in timings and "forces" not in timings


def test_plain_scene_creates_nothing_of_the_coupler(scene):
    completed, out, summary = scene("pour")
    log = (out / "log.lammps").read_text()
    # every coupler-made LAMMPS object is named sinter_* (fields, contact computes, fix external)
    assert "sinter_" not in log
    assert "external" not in log and "property/atom" not in log and "pair/local" not in log
    assert "running as plain LAMMPS" in completed.stdout
    assert summary["coupling_steps"] == 0 and summary["lammps_steps"] > 0
    assert not (out / "log.windows.lammps").exists()   # no stagger windows


def test_conduction_scene_makes_no_force_callback_and_no_current_solve(scene):
    _, out, summary = scene("conduction")
    log = (out / "log.lammps").read_text()
    assert "sinter_forces" not in log and "external" not in log
    assert "current_solves" not in summary


# ---- skipped solves say so -----------------------------------------------------------------


def test_no_electrode_contact_means_no_current_solve(scene):
    # in.joule starts with every particle in the air (inserted R away from the walls)
    completed, _, _ = scene("joule")
    assert "no particle touches an electrode: no current solve" in completed.stdout


def test_uniform_temperature_without_source_skips_conduction_and_says_so(scene):
    # in.conduction pours at 300 K on a 300 K plate with the 1000 K platen far above: nothing to solve
    completed, _, _ = scene("conduction")
    assert "conduction solve skipped" in completed.stdout


def test_conduction_is_skipped_while_nothing_can_change(scene):
    _, out, summary = scene("conduction")
    rows = list(csv.DictReader((out / "coupling.csv").open()))
    heated = [r for r in rows if float(r["theta_max"]) > INITIAL_TEMPERATURE]
    # the pour and most of the platen's descent: uniform 300 K, no source -> no thermal solve
    assert len(heated) < len(rows)
    assert summary["thermal_solves"] <= len(heated) + 1


def test_open_circuit_means_no_current_solve(scene):
    _, out, summary = scene("joule")
    rows = list(csv.DictReader((out / "coupling.csv").open()))
    closed = sum(float(r["current_mean"]) > 0.0 for r in rows)
    assert summary["current_solves"] <= closed + 1


def test_log_states_at_start_which_effects_are_on(scene):
    _, out, _ = scene("conduction")
    head = (out / "log.lammps").read_text()[:4000]
    assert "coupled effects on: conduction" in head


# ---- the scenes' physics ------------------------------------------------------------------


def test_conduction_heats_from_the_platen_within_the_wall_temperatures(scene):
    _, out, summary = scene("conduction")
    frame = _read_dump(out / "snapshot.end_hold.lammpstrj")
    theta, x, radius = frame["d_temperature"], frame["x"], frame["radius"]
    # maximum principle: no source, walls at 300 K and 1000 K
    assert theta.min() >= INITIAL_TEMPERATURE - 1e-9 and theta.max() <= PLATEN_TEMPERATURE
    assert theta.max() > INITIAL_TEMPERATURE + 1.0
    top = x + radius > np.max(x + radius) - radius      # the layer pressed by the platen
    bottom = x - radius < BOX_LO_X + radius             # the layer on the cold plate
    assert theta[top].mean() > theta[bottom].mean()
    assert abs(summary["energy_residual"]) < ENERGY_RESIDUAL_MAX


def test_joule_heats_the_closed_circuit_with_the_electrode_current(scene):
    _, out, summary = scene("joule")
    frame = _read_dump(out / "snapshot.end_hold.lammpstrj")
    carrying = frame["d_current"] != 0.0
    assert carrying.sum() == N_REDUCED - summary["floating_particles"] > 0
    np.testing.assert_allclose(frame["d_current"][carrying], ELECTRODE_CURRENT, rtol=EQUAL_ELECTRODE_RTOL)
    assert np.all(frame["d_joule"][carrying] > 0.0)
    assert frame["d_temperature"].mean() > INITIAL_TEMPERATURE + 1.0
    assert abs(summary["energy_residual"]) < ENERGY_RESIDUAL_MAX


def _platen_x(out: pathlib.Path) -> float:
    match = re.search(r"mixture: platen at x = ([-+0-9.eE]+) m", (out / "log.lammps").read_text())
    return float(match.group(1))


def _contact_radius(r_i, r_j, d):
    """Eq 7-12: L_i = (d + (R_i^2 - R_j^2)/d)/2, a^2 = R_i^2 - L_i^2."""
    L_i = 0.5 * (d + (r_i**2 - r_j**2) / d)
    return np.sqrt(np.maximum(r_i**2 - L_i**2, 0.0))


def test_mixture_insulating_particles_carry_almost_no_current(scene):
    _, out, _ = scene("mixture")
    frame = _read_dump(out / "snapshot.end_hold.lammpstrj")
    conductor, insulator = frame["type"] == 1, frame["type"] == 2
    assert conductor.sum() > 0 and insulator.sum() > 0
    metal_mean = frame["d_current"][conductor].mean()
    assert metal_mean > 0.0
    assert frame["d_current"][insulator].mean() < INSULATOR_CURRENT_RATIO_MAX * metal_mean
    # they are heated by their metal neighbours only, so they stay cooler
    assert frame["d_temperature"][insulator].mean() < frame["d_temperature"][conductor].mean()


def test_mixture_current_is_conserved(scene):
    """Kirchhoff's current law at every particle, from the dumped potentials and positions with
    the Holm conductances 2 sigma_ij a (sigma_ij harmonic mean) written out here, and the current
    into the anode equal to the current out of the cathode, V / R (R from summary.json)."""
    _, out, summary = scene("mixture")
    frame = _read_dump(out / "snapshot.end_hold.lammpstrj")
    n = len(frame["id"])
    pos = np.stack([frame["x"], frame["y"], frame["z"]], axis=1)
    radius, phi = frame["radius"], frame["d_potential"]
    sigma = np.vectorize(SIGMA.get)(frame["type"].astype(int))
    pairs = cKDTree(pos).query_pairs(2.0 * radius.max(), output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    d = np.linalg.norm(pos[i] - pos[j], axis=1)
    touching = d < radius[i] + radius[j]
    i, j, d = i[touching], j[touching], d[touching]
    g = 2.0 * (2.0 * sigma[i] * sigma[j] / (sigma[i] + sigma[j])) * _contact_radius(radius[i], radius[j], d)
    flow = g * (phi[i] - phi[j])                         # A, from i to j
    net_out = np.bincount(i, flow, n) - np.bincount(j, flow, n)
    # electrode contacts: sphere-plane contact radius a_w^2 = 2 R delta - delta^2, g_w = 2 sigma_i a_w
    delta_anode = radius - (frame["x"] - BOX_LO_X)
    delta_cathode = radius - (_platen_x(out) - frame["x"])

    def wall_g(delta):
        delta = np.clip(delta, 0.0, radius)
        return 2.0 * sigma * np.sqrt(delta * (2.0 * radius - delta))

    into_from_anode = wall_g(delta_anode) * (PLATE_VOLTAGE - phi)
    out_to_cathode = wall_g(delta_cathode) * phi
    total = PLATE_VOLTAGE / summary["resistance"]
    imbalance = into_from_anode - out_to_cathode - net_out
    assert np.abs(imbalance).max() < KIRCHHOFF_IMBALANCE_RTOL * total
    assert into_from_anode.sum() == pytest.approx(total, rel=KIRCHHOFF_IMBALANCE_RTOL)
    assert out_to_cathode.sum() == pytest.approx(total, rel=KIRCHHOFF_IMBALANCE_RTOL)


# ---- impossible combinations stop before step 0 ------------------------------------------

SCENE_HEAD = [
    "variable N index 20",
    "variable seed index 1",
    f"include {INPUTS / 'zohdi2014_box.in'}",
    f"include {INPUTS / 'zohdi2014_material.in'}",
    f"include {INPUTS / 'scene_bed.in'}",
    f"include {INPUTS / 'scene_press.in'}",       # walls `bottom` and `platen`, with contacts
    "fix side all wall/gran granular ${zohdi_wall_model} xplane NULL 5.0",   # no contacts, never touched
]
THERMAL = "fix heat all sinter/thermal temperature 300 capacity 100 conductivity 100"
ZOHDI = "fix current all sinter/electric model zohdi electrode bottom 1e3 electrode platen 1e3 sigma 0.1"
ERROR_LINE = re.compile(r"^(?P<file>\S+):(?P<line>\d+): (?P<message>.+)$")

# (lines after SCENE_HEAD, 1-based line of the error within the whole script, words the message must hold)
IMPOSSIBLE = {
    "joule_heating_without_temperature": (
        [ZOHDI + " absorption 0.5"], 8, ["Joule heating", "temperature", "sinter/thermal"]),
    "kirchhoff_heat_without_temperature": (
        ["fix current all sinter/electric model kirchhoff anode bottom cathode platen current 10 sigma 0.1"],
        8, ["Joule heating", "sinter/thermal"]),
    "electrode_is_not_a_wall": (
        [THERMAL, ZOHDI.replace("electrode platen", "electrode lid") + " absorption 0.5"], 9,
        ["electrode lid", "not a wall fix", "contacts"]),
    "electrode_wall_without_contacts": (
        [THERMAL, ZOHDI.replace("electrode platen", "electrode side") + " absorption 0.5"], 7,
        ["fix side", "electrode", "contacts"]),
    "thermal_wall_without_contacts": (
        [THERMAL + " wall side fixed 1000"], 7, ["fix side", "thermal wall", "contacts"]),
}


@pytest.mark.parametrize("case", list(IMPOSSIBLE))
def test_impossible_combination_stops_before_step_0(tmp_path, case):
    lines, error_line, words = IMPOSSIBLE[case]
    script = tmp_path / "in.impossible"
    script.write_text("\n".join(SCENE_HEAD + lines + ["run 10"]) + "\n")
    out = tmp_path / "out"
    completed = run_sinter(script, "--out", out, "--quiet", cwd=tmp_path)
    assert completed.returncode == 2, completed.stderr
    message = completed.stderr.strip().splitlines()[-1]
    parsed = ERROR_LINE.match(message)
    assert parsed, message
    assert pathlib.Path(parsed["file"]).name == script.name and int(parsed["line"]) == error_line, message
    for word in words:
        assert word in parsed["message"], message
    assert not (out / "log.lammps").exists()   # LAMMPS never started


def test_current_only_is_a_possible_combination(tmp_path):
    """absorption 0: current without heat needs no temperature field (a run of 10 steps)."""
    script = tmp_path / "in.current_only"
    script.write_text("\n".join(SCENE_HEAD + [ZOHDI + " absorption 0", "run 10"]) + "\n")
    completed = run_sinter(script, "--out", tmp_path / "out", "--quiet", cwd=tmp_path)
    assert completed.returncode == 0, completed.stderr


def test_current_without_heat_lists_only_current_and_makes_no_joule_field(tmp_path):
    script = tmp_path / "in.current_only"
    script.write_text("\n".join(SCENE_HEAD + [
        ZOHDI + " absorption 0",
        "run 10",
        "write_dump all custom final.dump id x d_current",
    ]) + "\n")
    out = tmp_path / "out"
    completed = run_sinter(script, "--out", out, "--quiet", cwd=tmp_path)
    assert completed.returncode == 0, completed.stderr
    assert json.loads((out / "summary.json").read_text())["effects"] == ["current"]
    log = (out / "log.lammps").read_text()
    assert "d_joule" not in log
