"""``sinter study accuracy`` (issue 22): its measures against closed forms, the quick study end to end,
and the README's accuracy section regenerated from the committed results.csv.

The quick study (coupler/study/ladder.py: lammps_inputs/in.study_bed, 88 particles pre-packed as an
fcc lattice, the platen pressing, all effects, unequal electrode currents, 0.15 s; windows 0.01 and
0.005 s at the step 3.125e-4 s, reference 6.25e-4 s, check 3.125e-4 s at the same step, a step
ladder point at 6.25e-4 s; the paper's walls, conducting walls, and the paper's walls with a contact
event) runs 30 real ``sinter run``s, ~25 s of CPU (measured; the fixture runs it once).
"""
from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from conftest import REPO, subprocess_env
from coupler.study import orders, readme, report
from coupler.study.ladder import (EVENT_SCENES, PAPER_WINDOW, REFERENCE_FACTOR, ROUND_OFF_ERROR, SMALL, StepScale,
                                  build_ladder)
from coupler.study.measures import OBSERVABLES, lens_volumes, union_ratio
from coupler.study.runs import read_run

CW = "conducting walls"
# With conducting walls the fixed-point map contracts by ~1e-5 per iteration (measured), so even
# TOL 1e-2 stops one or two iterations short of TOL 1e-8 and leaves a splitting error of ~1e-9 in
# the temperature (measured 4e-9); 1e-6 is far above that and far below loose coupling's lag
# (measured ~1e-2 at the same window).
SPLITTING_MAX = 1e-6
LOOSE_OVER_FIXED_MIN = 1e3
# A round-off change of the initial state (1e-14) measured to move every observable of the
# pre-packed bed by at most 6e-14 (the poured in.zohdi2014: 2e-11); 1e-9 allows 1e4 times more
# amplification and is still far below every window error the quick study reports (>= 1e-6).
NOISE_FLOOR_MAX = 1e-9
# The contact event's discontinuity (the paper's wall rule and the current switch at a window's
# end) measured to leave the reference's own error in the mean temperature curve 180 times the
# smooth scene's (5.2e-3 against 2.9e-5); 20 is well below that and far above what the two smooth
# scenes differ by (1.4x).
EVENT_OVER_SMOOTH_MIN = 20.0
# The stagger holds the fields over a window: first order in the window. Fixed-point's two-rung
# orders in the quick study's smooth scenes measured 0.83 to 1.42 (the full study's five-rung fits
# 1.01 to 1.34); an error floor or a self-comparison would give ~0, a wrong window axis a factor
# off: [0.5, 2.0] tells them apart.
ORDER_RANGE = (0.5, 2.0)
# The trapezoidal heat update with conducting walls conserves energy but for the sparse solves'
# residual (measured 5e-13 fixed-point, 1e-10 Aitken); 1e-8 is far above both, far below a leak.
ENERGY_RESIDUAL_MAX = 1e-8


# ---- the measures against closed forms (no LAMMPS) ----------------------------------------------
def test_order_fit_recovers_a_power_law_and_drops_unresolved_rungs():
    h = np.array([5e-3, 2.5e-3, 1.25e-3, 6.25e-4])
    fit = orders.fit_order(h, 3.0 * h ** 1.5)
    assert fit["order"] == pytest.approx(1.5, abs=1e-12) and fit["quality"] == pytest.approx(1.0, abs=1e-12)
    assert fit["points"] == 4 and [p for *_, p in fit["steps"]] == pytest.approx([1.5] * 3, abs=1e-12)
    errors = 3.0 * h ** 1.5
    floor = errors[-1] * 1.01           # the finest rung is at the floor: left out of the fit
    fit = orders.fit_order(h, errors * np.array([1.0, 1.1, 0.9, 1.0]), floor)
    assert fit["points"] == 3 and 1.0 < fit["order"] < 2.0 and fit["quality"] < 1.0
    assert math.isnan(orders.fit_order(h[:1], errors[:1])["order"])


def test_bond_count_error_is_the_l1_delay_of_the_counts():
    """Counts that step up by 1 every 0.1 s from 1 to 10, against the same counts a time d late:
    int |n - n_ref| dt = 9 d over int n_ref dt = 5.5 on [0, 1), the error 9 d / 5.5 (first order in
    the delay, where the max norm would stay 1 / 10)."""
    from coupler.study.measures import count_curve_error

    t = np.linspace(0.0, 1.0, 1001)
    ref = np.minimum(np.floor(t * 10.0 + 1e-9) + 1.0, 10.0)
    for d in (0.04, 0.02, 0.01):
        late = np.minimum(np.floor((t - d) * 10.0 + 1e-9).clip(0.0) + 1.0, 10.0)
        assert count_curve_error(t, late, t, ref) == pytest.approx(9.0 * d / 5.5, rel=1e-9)
    coarse = t[::50]   # recorded at coarser window ends: held in between
    assert count_curve_error(coarse, ref[::50], t, ref) == pytest.approx(0.0, abs=1e-12)
    assert count_curve_error(t, ref, t, ref) == 0.0


@pytest.mark.parametrize("r1, r2, d", [(0.075, 0.075, 0.12), (0.1, 0.05, 0.13), (0.1, 0.05, 0.03)])
def test_lens_volume_is_the_two_caps(r1, r2, d):
    """The lens of two spheres is a cap of each, cut by the radical plane at x = (d^2 + r1^2 - r2^2)/2d
    from sphere 1; a sphere inside the other shares all of its volume."""
    got = lens_volumes(np.array([[0.0, 0.0, 0.0], [d, 0.0, 0.0]]), np.array([r1, r2]))
    if d <= abs(r1 - r2):
        expected = 4.0 / 3.0 * np.pi * min(r1, r2) ** 3
    else:
        x = (d ** 2 + r1 ** 2 - r2 ** 2) / (2.0 * d)
        cap = lambda r, height: np.pi * height ** 2 * (3.0 * r - height) / 3.0   # noqa: E731
        expected = cap(r1, r1 - x) + cap(r2, r2 - (d - x))
    assert got == pytest.approx([expected], rel=1e-12)
    volumes = 4.0 / 3.0 * np.pi * (r1 ** 3 + r2 ** 3)
    assert union_ratio(np.array([[0.0, 0.0, 0.0], [d, 0.0, 0.0]]), np.array([r1, r2])) == \
        pytest.approx(1.0 - expected / volumes, rel=1e-12)


def test_cheapest_setting_counts_the_reference_error_and_refuses_uncertifiable_targets():
    runs = [{"setting": "a", "value": 0.004, "cpu_seconds": 5.0},
            {"setting": "b", "value": 0.02, "cpu_seconds": 2.0},
            {"setting": "c", "value": 0.2, "cpu_seconds": 1.0}]
    assert orders.cheapest(runs, 0.1, 1e-3, 0.0)["setting"] == "b"
    assert orders.cheapest(runs, 0.01, 1e-3, 0.0)["setting"] == "a"
    assert orders.cheapest(runs, 0.0045, 1e-3, 0.0)["note"] == "no measured setting"   # 0.004 + 0.001 > target
    # certifiable only where the reference's own error and the noise floor are <= target / 3
    assert orders.cheapest(runs, 0.01, 0.0034, 0.0, SMALL)["note"].startswith("not certifiable: the reference's own error")
    assert orders.cheapest(runs, 0.01, 0.0033, 0.0, SMALL)["setting"] == "a"   # 0.0033 <= 0.01 / 3, 0.004 + 0.0033 <= 0.01
    assert orders.cheapest(runs, 0.1, 0.0, 0.04, SMALL)["note"].startswith("not certifiable: the noise floor")


def test_every_window_is_a_whole_number_of_steps_and_no_run_shares_the_reference_window():
    """The study's steps divide every window of its ladder (a window ladder then changes the window
    alone); the check halves the reference's window alone; only the default keeps the scene's step."""
    scale = StepScale(20.0, 2.2929e-4)
    BASE = [["box_half_width", "0.32"]]   # noqa: N806 (a perturbation scales it)
    for quick in (True, False):
        ladder = build_ladder(quick)
        assert ladder.settings[0].is_default and sum(s.is_default for s in ladder.settings) == 1
        assert {"paper", CW} <= set(ladder.scenes) and any(s in ladder.scenes for s in EVENT_SCENES)
        for scene in ladder.scenes:
            ref, check = ladder.references(scene)
            assert check.dt_max == ref.dt_max / 2 and check.step == ref.step   # the window alone
            for s in ladder.settings:
                if s.scene != scene:
                    continue
                if s.role not in ("reference", "check"):
                    assert s.dt_max >= REFERENCE_FACTOR * ref.dt_max, s
                if s.is_default:
                    assert s.step is None and all(v[0] != "steps_per_contact" for v in s.variables([]))
                    continue
                n = s.dt_max / s.step
                assert n == round(n) and n >= 1, s
                assert s.role in ("step", "check") or s.step == ref.step, s   # the ladders run the reference's step
                given = float(dict((v[0], v[1]) for v in s.variables(BASE, scale))["steps_per_contact"])
                assert scale.steps_per_contact * scale.step / given == pytest.approx(s.step, rel=1e-14)
            if scene not in EVENT_SCENES:   # (the contact-event scenes run the window ladder alone)
                assert any(s.role == "step" and s.scene == scene and s.dt_max == PAPER_WINDOW for s in ladder.settings)


def test_a_script_without_the_coupling_variables_is_refused(tmp_path):
    script = tmp_path / "in.plain"
    script.write_text("units si\natom_style sphere\n")
    proc = subprocess.run([sys.executable, "-m", "coupler", "study", "accuracy", str(script), "--out", str(tmp_path / "out")],
                          cwd=tmp_path, env=subprocess_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "never reads the variable stagger_tol" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "out").exists()


def test_readme_section_is_what_the_committed_results_csv_generates():
    text = (REPO / "README.md").read_text()
    res = report.Results(report.read_csv(REPO / "runs" / "accuracy" / "results.csv"))
    section = readme.readme_section(res)
    assert report.replace_section(text, section) == text, "README accuracy section: run sinter study accuracy --report --readme"
    assert (REPO / "runs" / "accuracy" / report.FIGURE).exists()


# ---- the quick study end to end -----------------------------------------------------------------
@pytest.fixture(scope="module")
def quick_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("accuracy")
    proc = subprocess.run([sys.executable, "-m", "coupler", "study", "accuracy", "--quick", "--out", str(out)],
                          cwd=out, env=subprocess_env(), capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return out, report.Results(report.read_csv(out / "results.csv")), proc.stdout


def test_quick_study_reports_reference_noise_orders_and_targets(quick_study):
    out, res, stdout = quick_study
    png = (out / report.FIGURE).read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    names = [o.name for o in OBSERVABLES]
    scenes = sorted({r["scene"] for r in res.of("run")})
    assert {"paper", CW, EVENT_SCENES[0]} <= set(scenes)
    for scene in scenes:
        ref, check = res.reference(scene), res.reference(scene, "check")
        assert check["dt_max"] == ref["dt_max"] / 2 and check["step"] == ref["step"]
        # the reference's own error: in the window (its check), in the step (the rungs' step halved
        # at the paper's window), and their sum, which the targets count
        for n in names:
            part = {r["role"]: r["value"] for r in res.of("reference error", scene=scene, observable=n)}
            assert set(part) == {"window", "step", "total"}, part
            assert part["total"] == pytest.approx(part["window"] + part["step"], rel=1e-5, abs=1e-300)
        # every run but the default ran at the step it was set to (a rejected window is redone
        # smaller, so the mean step is at most the set one)
        for r in res.of("run", scene=scene):
            if not r["default"]:
                assert r["mechanics_step"] <= r["step"] * (1 + 1e-9), r
                if r["rejections"] == 0:
                    assert r["mechanics_step"] == pytest.approx(r["step"], rel=1e-6), r
        ladder = [r for r in res.of("run", scene=scene) if r["role"] in ("ladder", "step")]
        assert min(r["dt_max"] for r in ladder) >= REFERENCE_FACTOR * ref["dt_max"]
        for n in names:
            # the reference's own error is measured (finite, and not 0: its check differs)
            assert math.isfinite(res.value("reference error", scene=scene, observable=n))
            assert res.value("noise floor", scene=scene, observable=n) <= NOISE_FLOOR_MAX
            assert len(res.of("target", scene=scene, observable=n)) == len(orders.TARGETS)
            # (undefined only where every run reproduced the reference exactly: the bonds of a scene
            # whose bonds all form at the same strains)
            errs = [e["value"] for e in res.of("error", scene=scene, observable=n)]
            assert math.isfinite(res.value("reference ratio", scene=scene, observable=n)) or not any(errs)
        assert res.value("reference error", scene=scene, observable="positions per atom") > 0.0
        for r in ladder:   # every ladder run has every error, none of them a self-comparison 0
            errors = res.of("error", setting=r["setting"])
            assert {e["observable"] for e in errors} == set(names)
            assert all(e["value"] > 0.0 for e in errors if e["observable"] == "positions per atom")
    orders_paper = res.of("order", scene="paper", coupling="fixed-point", tol=1e-8)
    assert {r["observable"] for r in orders_paper} == set(names)
    assert {r["observable"] for r in res.of("step order", scene="paper", coupling="fixed-point")} == set(names)
    default = res.default
    assert default["relative_cost"] == 1.0 and default["dt_max"] == 0.005 and default["tol"] == 5e-4
    assert "reference's own error" in stdout and "noise floor" in stdout
    # the default keeps the scene's own step, which no other run has
    assert math.isnan(default["step"]) and default["mechanics_step"] != pytest.approx(res.reference("paper")["step"])


def test_quick_study_reference_is_finer_than_the_ladder_in_the_smooth_scenes(quick_study):
    """The pre-packed bed converges: in both smooth scenes the reference's own error (against its
    check) in the per-atom fields (temperature and positions by atom id) is below the error of
    every ladder run (measured 0.11-0.44 of the smallest; the curves of --quick's coarse reference
    are not resolved that far, the full study's are); with the contact event the paper's wall rule
    spoils even the reference's mean temperature curve."""
    _, res, _ = quick_study
    for scene in ("paper", CW):
        runs = [r for r in res.of("run", scene=scene) if r["role"] == "ladder"]
        for name in ("theta per atom", "positions per atom"):
            own = res.value("reference error", scene=scene, observable=name)
            for r in runs:
                error = res.value("error", setting=r["setting"], observable=name)
                assert ROUND_OFF_ERROR < own < error, (scene, name, r["setting"], own, error)
    smooth, event = (res.value("reference error", scene=s, observable="theta mean") for s in ("paper", EVENT_SCENES[0]))
    assert event >= EVENT_OVER_SMOOTH_MIN * smooth, (event, smooth)


def test_quick_study_separates_the_reference_and_measures_first_order(quick_study):
    """In both smooth scenes the reference's own error in the window (against its check at half its
    window, the same step) is at most SMALL of the smallest ladder error in every observable
    (measured at most 0.084), and fixed-point's order in the window is first order."""
    _, res, _ = quick_study
    for scene in ("paper", CW):
        for obs in OBSERVABLES:
            ratio = res.one("reference ratio", scene=scene, observable=obs.name)
            assert ratio["value"] <= SMALL, (scene, obs.name, ratio)
            order = res.one("order", scene=scene, coupling="fixed-point", tol=1e-8, observable=obs.name)
            assert ORDER_RANGE[0] <= order["value"] <= ORDER_RANGE[1], (scene, obs.name, order)


def test_quick_study_regenerates_a_readme_from_its_csv(quick_study, tmp_path):
    out, res, _ = quick_study
    readme = tmp_path / "README.md"
    readme.write_text(f"# title\n\n{report.BEGIN}\nstale-section-text\n{report.END}\n\n## next\n")
    proc = subprocess.run([sys.executable, "-m", "coupler", "study", "accuracy", "--report", "--out", str(out),
                           "--readme", str(readme)], cwd=tmp_path, env=subprocess_env(), capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    text = readme.read_text()
    assert "stale-section-text" not in text and text.startswith("# title") and text.endswith("## next\n")
    for obs in OBSERVABLES:
        assert f"| {obs.label} |" in text
    assert f"{res.default['cpu_seconds']:.1f} s" in text


def test_conducting_walls_splitting_error_is_small_and_loose_lags(quick_study):
    """Runs at the same window with conducting walls (no rejection: the same window sequence): the
    splitting error alone, a diagnostic the study does not report (it compares with a reference of
    another window)."""
    from coupler.study.measures import errors

    out, res, _ = quick_study
    run = {r["setting"]: read_run(out / "runs" / _slug(r["setting"])) for r in res.of("run", scene=CW)}
    step = f" step {res.reference(CW)['step']:g}"
    tight = run[f"{CW} fixed-point tol 1e-08 window 0.005{step}"]
    assert all(r["rejections"] == 0 for r in res.of("run", scene=CW))
    for tol in ("0.01", "0.0005"):
        e = errors(run[f"{CW} fixed-point tol {tol} window 0.005{step}"], tight)
        assert e["theta per atom"] <= SPLITTING_MAX and e["theta mean"] <= SPLITTING_MAX, (tol, e)
    loose = errors(run[f"{CW} loose window 0.005{step}"], tight)["theta per atom"]
    fixed = errors(run[f"{CW} fixed-point tol 0.01 window 0.005{step}"], tight)["theta per atom"]
    assert loose >= LOOSE_OVER_FIXED_MIN * max(fixed, 1e-15), (loose, fixed)


def test_energy_is_conserved_with_conducting_walls(quick_study):
    _, res, _ = quick_study
    for row in res.of("run"):
        if row["scene"] == CW:
            assert row["energy_residual"] <= ENERGY_RESIDUAL_MAX, row
        else:   # fixed-temperature walls: their heat flow is not metered, the residual is undefined
            assert math.isnan(row["energy_residual"])


def _slug(name: str) -> str:
    from coupler.study.runs import slug

    return slug(name)


def test_reuse_takes_a_finished_run_only_with_the_same_settings(quick_study):
    """--reuse: a run folder that ran with the same -var list is taken as it is (its recorded cost);
    one whose recorded list differs is not."""
    import json

    from coupler.study.core import scene_variables
    from coupler.study.ladder import DEFAULT_SCRIPT
    from coupler.study.runs import run_setting, script_timestep, slug

    out, res, _ = quick_study
    ladder = build_ladder(True)
    base = scene_variables(DEFAULT_SCRIPT, [], True)
    scale = StepScale(20.0, script_timestep(out / "runs" / slug(ladder.settings[0].name)))
    setting = next(s for s in ladder.settings if s.role == "reference" and s.scene == "paper")
    folder = out / "runs" / slug(setting.name)
    stamp = (folder / "summary.json").stat().st_mtime_ns
    got = run_setting(setting, DEFAULT_SCRIPT, base, out, True, scale, reuse=True)
    recorded = float(folder.with_name(folder.name + ".cpu").read_text())
    assert got["reused"] and got["cpu_seconds"] == recorded
    assert res.reference("paper")["cpu_seconds"] == pytest.approx(recorded, rel=1e-5)   # results.csv: 6 digits
    assert (folder / "summary.json").stat().st_mtime_ns == stamp
    assert json.loads(folder.with_name(folder.name + ".var").read_text()) == setting.variables(base, scale)
    # a run on record with other settings is run again (the cheapest run of the quick study)
    cheap = next(s for s in ladder.settings if s.role == "ladder" and s.dt_max == 0.01 and s.scene == "paper")
    folder = out / "runs" / slug(cheap.name)
    record = folder.with_name(folder.name + ".var")
    record.write_text(json.dumps([["stagger_tol", "1"]]) + "\n")
    got = run_setting(cheap, DEFAULT_SCRIPT, base, out, True, scale, reuse=True)
    assert not got.get("reused") and json.loads(record.read_text()) == cheap.variables(base, scale)
