"""The field update of a coupling window against its reference path, per atom id, on a real
coupled run (the compacted bed of ``sinter bench coupling``, 500 spheres, 1 rank).

One heat solve per window (fixes/fix_thermal.py ``_trial_unread``): when nothing feeds the
mechanics the window is accepted at its first iteration whatever its temperatures, and with
``current accepted`` the accept re-solves eq 36 with the Joule heat of the accepted state, so
the trial's theta^{L+1,1} is replaced before anything reads it. Skipping the trial must give
bitwise the same run: the reference is the same run with the trial solved (the predicate
switched off), compared per atom id with no tolerance (the same inputs reach the same solve);
a fix that reads the trial (sigma depending on theta) keeps it.
"""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mpi4py.MPI")  # before lammps (docs/design.md sec. 3)

from conftest import read_dump, run_script_in_process  # noqa: E402
from coupler.bench.coupling import write_bed_script  # noqa: E402
from fixes.fix_thermal import ThermalFix  # noqa: E402

WINDOWS = 6
COLUMNS = "id x y z d_temperature d_current d_joule"


def _bed_run(tmp_path, name, sigma_law=""):
    script = write_bed_script(tmp_path / "in.bed", 500, "fields", WINDOWS)
    text = script.read_text()
    if sigma_law:
        text = text.replace("sigma 0.1 absorption 0.5", f"sigma 0.1 absorption 0.5 sigma_law {sigma_law}")
    text += f"write_dump all custom end.dump {COLUMNS} modify sort id format float %.17g\n"
    folder = tmp_path / name
    folder.mkdir()
    status, summary, _ = run_script_in_process(folder, text)
    assert status == 0
    return summary, read_dump(folder / "out" / "end.dump")


def test_one_heat_solve_per_window_gives_the_trial_and_resolve_bitwise(tmp_path, monkeypatch):
    once, dump_once = _bed_run(tmp_path, "once")
    monkeypatch.setattr(ThermalFix, "_trial_unread", lambda self, ctx: False)
    twice, dump_twice = _bed_run(tmp_path, "twice")
    assert once["coupling_steps"] == twice["coupling_steps"] == WINDOWS
    assert once["thermal_solves"] == WINDOWS            # one solve per window, at the accept
    assert twice["thermal_solves"] == 2 * WINDOWS       # the trial and its re-solve
    assert np.array_equal(dump_once["id"], dump_twice["id"])
    for name in COLUMNS.split()[1:]:
        assert np.array_equal(dump_once[name], dump_twice[name]), name
    assert np.ptp(dump_once["d_temperature"]) > 1.0 and np.max(dump_once["d_joule"]) > 0.0   # something moved
    assert once["heat_in"] == twice["heat_in"]


def test_a_fix_reading_the_trial_temperature_keeps_the_trial(tmp_path):
    # sigma(theta) (eq 50): sinter/electric's accept solves with the iterate's temperatures
    summary, _ = _bed_run(tmp_path, "sigmoid", sigma_law="sigmoid 600 1.0 0.01")
    assert summary["thermal_solves"] == 2 * WINDOWS


def test_contact_arrays_are_reused_only_when_no_graph_holds_them():
    """FieldComm.contacts writes the touching pairs' distances and areas into kept arrays when
    no graph of an earlier call is alive (no fresh pages per window), and into new ones while
    one is: a live graph's values never change under it."""
    import math
    import weakref

    from coupler.engine import Engine
    from coupler.graph import build_graph

    a = 0.97 * 0.15 * math.sqrt(2.0)
    eng = Engine()
    try:
        for line in ["units si", "atom_style sphere", "atom_modify map array", "boundary p p p",
                     "comm_modify vel yes", "region box block 0 0.6 0 0.6 0 0.6 units box", "create_box 1 box",
                     f"lattice fcc {a} origin 0.25 0.25 0.25", "create_atoms 1 box",
                     "set type 1 diameter 0.15", "set type 1 density 2000", "neighbor 0.03 bin",
                     "pair_style granular", "pair_coeff * * hertz/material 1e7 0.3 0.3 tangential linear_nohistory 1.0 0.1",
                     "run 0"]:
            eng.command(line)
        live = build_graph(eng).local
        kept = {name: np.array(v) for name, v in (("d", live.distance), ("a", live.pair_geometry()[0]),
                                                   ("area", live.pair_geometry()[1]))}
        eng.command("displace_atoms all random 0.0002 0.0002 0.0002 5 units box")
        eng.command("run 0")
        moved = build_graph(eng).local
        assert not np.array_equal(moved.distance, kept["d"])   # the positions changed...
        for name, values in zip(kept, (live.distance, *live.pair_geometry())):
            assert np.array_equal(values, kept[name]), name     # ... the live graph's values did not
        buffers = {name: weakref.ref(v) for name, v in live.exchange._contact_buffers.items()}   # not held
        expected = np.array(moved.distance)
        del moved   # released: the next call writes its arrays again
        again = build_graph(eng).local
        assert again.distance.base is buffers["d"]() is not None and np.array_equal(again.distance, expected)
        assert np.array_equal(live.distance, kept["d"])
    finally:
        eng.close()
