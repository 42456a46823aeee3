"""coupler.engine.Engine against real LAMMPS (the tiny granular system of conftest.py).

Checkpoint/restore is compared with ``==`` (the stagger relies on a re-run window being the
same window), contacts against a brute-force all-pairs search on the same positions, and
the 2-rank case runs this file under the venv's ``mpirun -np 2`` (see ``mpi_main``).
"""
from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from conftest import GRANULAR_MODEL, MPIRUN, granular_lines, read_dump, subprocess_env

from coupler.engine import DYNAMIC_ARRAYS, Engine, LammpsError

WINDOW_STEPS = 300     # 0.06 s of a falling bed: displacements >> skin, so LAMMPS re-neighbours
SKIN = 0.01            # neighbor skin of granular_lines (m)
# A centre distance from LAMMPS (ghost coordinates x +- L under periodic boundaries, its own
# operation order) and from numpy differ by a few ulps of ~1 m: 1e-12 m leaves room for that
# and is 8 orders below any real mismatch (a pair a skin away is 1e-2 m off).
DISTANCE_TOL = 1e-12


def make_engine(**kw) -> Engine:
    engine = Engine()
    engine.commands(granular_lines(**kw))
    engine.command("run 300")
    return engine


def by_tag(engine: Engine, names=("x", "v", "omega")) -> dict[str, np.ndarray]:
    order = np.argsort(engine.tags())
    return {name: engine.atoms(name)[order].copy() for name in names}


def assert_equal_by_tag(state: dict, reference: dict) -> None:
    for name, values in reference.items():
        assert np.array_equal(state[name], values), f"{name} differs by up to {np.abs(state[name] - values).max()}"


# ---- checkpoint / restore -----------------------------------------------------------------
# A settled bed (~4 contacts per sphere) is what makes bitwise reproduction a real test: with
# at most two forces on an atom, a+b == b+a hides any change of summation order.
SETTLE_STEPS = 5000    # 1 s of simulated time: the poured bed is at rest (KE ~2 J)


def settled_engine(**kw) -> Engine:
    engine = Engine()
    engine.commands(granular_lines(**kw))
    engine.command(f"run {SETTLE_STEPS}")
    return engine


@pytest.mark.parametrize("steps", [1, 20])
def test_step_rerun_from_checkpoint_is_bitwise(steps):
    """The issue's acceptance line: run from a checkpoint; restore; run again: x, v, omega
    identical (==), step and time restored (a short window: LAMMPS keeps its neighbour list)."""
    with settled_engine() as eng:
        eng.run(13)
        cp = eng.checkpoint()
        eng.run(steps)
        first = by_tag(eng)
        assert eng.step == cp.step + steps
        eng.restore(cp)
        assert (eng.step, eng.time, eng.dt) == (cp.step, cp.time, cp.dt)
        eng.run(steps)
        assert_equal_by_tag(by_tag(eng), first)


@pytest.mark.parametrize("sort", [None, "10 0.0"], ids=["default-sort", "resort-every-10"])
def test_window_rerun_with_reneighbouring_is_bitwise(sort):
    """run n (LAMMPS re-neighbours, and with sort every 10 steps re-orders its atoms) from a
    checkpoint; restore; run n again: x, v, omega are identical (==)."""
    with settled_engine(sort=sort) as eng:
        cp = eng.checkpoint(fresh=True)
        order_at_checkpoint = eng.tags().copy()
        eng.run(WINDOW_STEPS)
        first = by_tag(eng)
        # the window really re-neighboured (moved > skin/2 with `check yes`)
        assert np.abs(first["x"] - cp.arrays["x"]).max() > SKIN / 2
        if sort:
            assert not np.array_equal(eng.tags(), order_at_checkpoint), "atoms were not re-sorted"
        eng.restore(cp)
        eng.run(WINDOW_STEPS)
        assert_equal_by_tag(by_tag(eng), first)


def test_restore_then_run_with_energy_in_thermo():
    """restore() promises that ``run(n)`` after it works, whatever the thermo output."""
    with settled_engine(thermo="one") as eng:
        cp = eng.checkpoint()
        eng.run(1)
        first = by_tag(eng)
        eng.restore(cp)
        eng.run(1)
        assert eng.step == cp.step + 1
        # with pre yes LAMMPS recomputes the forces of the restored positions in its own
        # (re-sorted) order: one step later the state agrees to round-off
        for name in first:
            assert np.allclose(by_tag(eng)[name], first[name], rtol=1e-12, atol=1e-15), name


def test_restore_puts_back_every_array_by_tag_after_resorting():
    with make_engine(sort="10 0.0") as eng:
        eng.add_fields(["temperature"])
        eng.field("temperature")[...] = 300.0 + eng.tags()
        cp = eng.checkpoint()
        order_at_checkpoint = eng.tags().copy()
        eng.run(WINDOW_STEPS)
        eng.field("temperature")[...] = -1.0
        assert not np.array_equal(eng.tags(), order_at_checkpoint), "atoms were not re-sorted"
        eng.restore(cp)
        order = np.argsort(eng.tags())
        assert np.array_equal(eng.tags()[order], cp.tags)
        for name in DYNAMIC_ARRAYS + ("d_temperature",):
            assert np.array_equal(eng.atoms(name)[order], cp.arrays[name]), name
        assert eng.step == cp.step and eng.time == cp.time


# ---- per-atom fields ----------------------------------------------------------------------
def test_fields_are_lammps_per_atom_properties(granular_engine, tmp_path):
    eng = granular_engine
    eng.add_fields(["temperature", "current"])
    eng.add_fields(["current", "joule"])                     # an existing name is not re-created
    assert eng.fields == ("temperature", "current", "joule")
    values = 290.0 + 0.5 * eng.tags()
    eng.field("temperature")[...] = values
    eng.field("joule")[...] = 2.0
    assert np.array_equal(eng.atoms("d_temperature"), values)   # d_NAME, as LAMMPS names it
    # LAMMPS itself sees the written values: computes, variables and dumps
    eng.command("compute temperature_atom all property/atom d_temperature")
    eng.command("compute sum_temperature all reduce sum c_temperature_atom")
    eng.command("variable joule_atom atom d_joule")
    eng.command("compute sum_joule all reduce sum v_joule_atom")
    eng.command("variable mean_joule equal c_sum_joule/atoms")
    eng.command("run 0 post no")
    assert eng.global_compute_scalar("sum_temperature") == pytest.approx(values.sum(), rel=1e-15)
    assert eng.variable("mean_joule") == 2.0
    dump = tmp_path / "fields.dump"
    eng.command(f"write_dump all custom {dump} id d_temperature modify sort id format float %.17g")
    table = read_dump(dump)
    assert np.array_equal(table["d_temperature"], 290.0 + 0.5 * table["id"])
    with pytest.raises(KeyError):
        eng.field("no_such_field")


def test_fields_survive_restore_unless_asked(granular_engine):
    eng = granular_engine
    eng.add_fields(["temperature"])
    eng.field("temperature")[...] = 300.0 + eng.tags()
    cp = eng.checkpoint()
    eng.run(50)
    eng.field("temperature")[...] = 7.0
    eng.restore(cp, fields=False)        # the stagger's "fields keep their latest iterate"
    assert np.all(eng.field("temperature") == 7.0)
    eng.restore(cp)
    assert np.array_equal(eng.field("temperature"), 300.0 + eng.tags())


# ---- contacts -----------------------------------------------------------------------------
def brute_force_pairs(x: np.ndarray, radius: np.ndarray, periodic_lengths) -> dict:
    """All pairs with d < R_i + R_j, by the minimum image in periodic directions: index pair
    (i < j) -> distance. Vectorised over all N(N-1)/2 pairs (N is a few hundred)."""
    i, j = np.triu_indices(len(x), k=1)
    delta = x[i] - x[j]
    for axis, length in enumerate(periodic_lengths):
        if length:
            delta[:, axis] -= length * np.round(delta[:, axis] / length)
    d = np.sqrt((delta ** 2).sum(axis=1))
    touching = d < radius[i] + radius[j]
    return {(a, b): dist for a, b, dist in zip(i[touching], j[touching], d[touching])}


@pytest.mark.parametrize("boundary", ["f f f", "p p f"])
def test_contacts_are_exactly_the_touching_pairs(boundary):
    with Engine() as eng:
        eng.commands(granular_lines(boundary=boundary, n=250))
        eng.define_contact_computes()
        eng.command(f"run {SETTLE_STEPS}")
        eng.command("run 0 post no")
        c = eng.contacts()
        tags, x, radius = eng.tags(), eng.atoms("x"), eng.atoms("radius")
        periodic = (1.0, 1.0, 0.0) if boundary == "p p f" else (0.0, 0.0, 0.0)
        expected = brute_force_pairs(x, radius, periodic)
        expected = {tuple(sorted((int(tags[a]), int(tags[b])))): d for (a, b), d in expected.items()}
        found = {}
        for ti, tj, d in zip(c.tag_i, c.tag_j, c.distance):
            key = tuple(sorted((int(ti), int(tj))))
            assert key not in found, f"pair {key} listed twice"
            found[key] = d
        assert len(expected) > 50          # a settled bed: the test has pairs to compare
        assert set(found) == set(expected)
        worst = max(abs(found[k] - expected[k]) for k in expected)
        assert worst < DISTANCE_TOL
        if boundary == "p p f":             # pairs across the periodic sides were found too
            crossing = [k for k in expected
                        if np.abs(x[np.flatnonzero(tags == k[0])[0], :2]
                                  - x[np.flatnonzero(tags == k[1])[0], :2]).max() > 0.5]
            assert crossing, "no contact across a periodic boundary: the case is not exercised"


def test_contacts_before_the_computes_exist_is_an_error(granular_engine):
    with pytest.raises(RuntimeError, match="define_contact_computes"):
        granular_engine.contacts()


# ---- errors -------------------------------------------------------------------------------
def test_bad_command_raises_lammps_error_with_lammps_message(granular_engine):
    eng = granular_engine
    with pytest.raises(LammpsError) as caught:
        eng.command("fix broken all no_such_fix_style 1 2")
    assert "Unrecognized fix style 'no_such_fix_style'" in str(caught.value)
    assert caught.value.command == "fix broken all no_such_fix_style 1 2"
    assert not str(caught.value).startswith("ERROR")
    with pytest.raises(LammpsError, match="Illegal|Unknown|Expected"):
        eng.command("timestep not_a_number")
    eng.run(10)                            # LAMMPS stays usable after an error
    assert eng.step == 310


# ---- 2 ranks ------------------------------------------------------------------------------
# A re-run of the 2-rank window after atoms migrated follows another neighbour and
# communication order: it agrees with the first attempt to round-off, amplified over
# WINDOW_STEPS steps of a dense bed (measured up to 1e-13 of omega ~ 10 rad/s). 1e-10 of each
# array's largest magnitude is far above that and far below a physics change (forces taken
# at the full-step instead of the half-step velocity give 1e-4 of omega).
RERUN_REL_TOL = 1e-10


@pytest.fixture(scope="module")
def two_rank_result(tmp_path_factory):
    out = tmp_path_factory.mktemp("mpi") / "mpi.json"
    proc = subprocess.run([str(MPIRUN), "-np", "2", sys.executable, __file__, "--mpi", str(out)],
                          env=subprocess_env(), capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(out.read_text())


def test_two_rank_restore_is_exact_when_atoms_changed_rank(two_rank_result):
    result = two_rank_result
    assert result["ranks"] == 2
    assert result["migrated"] > 0, "no atom changed rank: the case is not exercised"
    assert all(result["atoms_per_rank_at_checkpoint"]), "one rank was empty"
    assert result["restored_exactly"], result["restored_mismatch"]
    assert result["atoms_after_rerun"] == result["natoms"]


def test_two_rank_contacts_are_each_on_one_rank(two_rank_result):
    assert two_rank_result["contacts"] > 100
    assert two_rank_result["contacts_each_once"] and two_rank_result["contacts_match_brute_force"]


def test_two_rank_rerun_after_migration_repeats_the_window(two_rank_result):
    difference, scale = two_rank_result["rerun_difference"], two_rank_result["rerun_scale"]
    for name in difference:
        assert difference[name] <= RERUN_REL_TOL * scale[name], (name, difference[name])


def mpi_main(out: pathlib.Path) -> None:
    """Under mpirun -np 2: a settled bed on a 2 x 1 x 1 processor grid, then pushed to slide
    at 2 m/s across the x mid-plane, so atoms change rank during the window."""
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    with Engine(comm) as eng:
        eng.commands(granular_lines(processors="2 1 1"))
        eng.add_fields(["temperature"])
        eng.define_contact_computes()
        eng.command(f"run {SETTLE_STEPS}")
        eng.field("temperature")[...] = 300.0 + eng.tags()
        eng.command("velocity all set 2.0 NULL NULL sum yes")
        eng.command("run 20")

        def gathered(names):
            parts = comm.allgather((eng.tags().copy(), {n: eng.atoms(n).copy() for n in names}))
            tags = np.concatenate([t for t, _ in parts])
            order = np.argsort(tags)
            return tags[order], {n: np.concatenate([a[n] for _, a in parts])[order] for n in names}

        cp = eng.checkpoint()
        tags_before = set(eng.tags().tolist())
        eng.run(WINDOW_STEPS)
        tags_after = set(eng.tags().tolist())
        first_attempt = gathered(("x", "v", "omega"))[1]
        migrated = comm.allreduce(len(tags_before ^ tags_after))
        eng.field("temperature")[...] = -1.0
        need_pre = eng.restore(cp)

        names = DYNAMIC_ARRAYS + ("d_temperature",)
        tags_now, now = gathered(names)
        saved = comm.allgather((cp.tags, cp.arrays))
        tags_cp = np.concatenate([t for t, _ in saved])
        order = np.argsort(tags_cp)
        mismatch = {n: float(np.abs(now[n] - np.concatenate([a[n] for _, a in saved])[order]).max())
                    for n in names}
        exact = np.array_equal(tags_now, tags_cp[order]) and all(v == 0.0 for v in mismatch.values())
        exact = exact and eng.step == cp.step and eng.time == cp.time
        eng.run(WINDOW_STEPS, pre=need_pre)
        atoms_after = comm.allreduce(eng.nlocal)
        rerun = gathered(("x", "v", "omega"))[1]
        rerun_difference = {n: float(np.abs(rerun[n] - first_attempt[n]).max()) for n in rerun}
        rerun_scale = {n: float(np.abs(first_attempt[n]).max()) for n in rerun}
        # contacts on 2 ranks: the union is the brute-force set, each pair on one rank only
        eng.command("run 0 post no")
        c = eng.contacts()
        pairs = comm.allgather([tuple(sorted(p)) for p in zip(c.tag_i.tolist(), c.tag_j.tolist())])
        all_pairs = [p for part in pairs for p in part]
        tags_g, state = gathered(("x", "radius"))
        expected = brute_force_pairs(state["x"], state["radius"], (0.0, 0.0, 0.0))
        expected = {tuple(sorted((int(tags_g[a]), int(tags_g[b])))) for a, b in expected}
        result = {
            "ranks": comm.Get_size(),
            "natoms": eng.natoms,
            "atoms_per_rank_at_checkpoint": comm.allgather(len(cp.tags)),
            "migrated": migrated,
            "restore_said_pre": bool(need_pre),
            "restored_exactly": bool(exact),
            "restored_mismatch": mismatch,
            "atoms_after_rerun": atoms_after,
            "rerun_difference": rerun_difference,
            "rerun_scale": rerun_scale,
            "contacts": len(all_pairs),
            "contacts_each_once": len(all_pairs) == len(set(all_pairs)),
            "contacts_match_brute_force": set(all_pairs) == expected and len(expected) > 0,
        }
    if comm.Get_rank() == 0:
        out.write_text(json.dumps(result, indent=2))


if __name__ == "__main__" and "--mpi" in sys.argv:
    mpi_main(pathlib.Path(sys.argv[sys.argv.index("--mpi") + 1]))


def test_rerun_with_a_moving_plugin_wall_named_through_a_variable_is_bitwise():
    """A fix wall/gran/soften whose style comes from a variable (``fix platen all ${wall} ...``,
    as the scenes write it) is checkpointed like one written out: a moving region wall's
    velocity is its displacement since the previous step, so a re-run that kept the first
    pass's previous position began with a wrong wall velocity (found by the accuracy study:
    windows at one step parted by 2e-3 radii)."""
    from fixes.plugin import ensure_built, load_command

    with settled_engine() as eng:
        eng.command(load_command(ensure_built(eng.comm)))
        eng.command("variable wall_style string wall/gran/soften")
        # a platen pressing down into the settled bed from 1 cm below its top, at 0.5 m/s
        top = float(np.max(eng.atoms("x")[:, 2] + eng.atoms("radius")))
        eng.command(f"variable platen_dz equal -0.5*(time-{eng.time!r})")
        eng.command(f"region platen plane 0 0 {top - 0.01!r} 0 0 -1 side in move NULL NULL v_platen_dz units box")
        eng.command(f"fix platen all ${{wall_style}} {GRANULAR_MODEL} region platen contacts")
        eng.run(1, pre=True)
        cp = eng.checkpoint()   # as the stagger's (a fresh one's set-up would hide it)
        eng.run(20)
        first = by_tag(eng)
        assert eng.fix_per_atom_array("platen")[:, 0].sum() > 0, "the platen touches nothing"
        eng.restore(cp)
        eng.run(20)
        assert_equal_by_tag(by_tag(eng), first)
