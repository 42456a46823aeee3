"""A thermo line with energy keywords (LAMMPS's default style: pe, press) and the passes after a
restore (fixes/plugin/sinter_tallies.cpp, coupler/engine.py checkpoint/restore).

``run N pre no`` computes the thermo line of its first step, and compute pe / pressure refuse
when that step's forces tallied no energy / virial -- after reset_timestep they did not. The
checkpoint now keeps the pair style's tallies of its step and the restore puts them back, so
such a pass runs without LAMMPS's set-up, as it does for a thermo line without energy keywords.
"""
from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from conftest import MPIRUN, granular_lines, subprocess_env
from coupler import engine as engine_module
from coupler import field_comm
from coupler.engine import Engine, LammpsError

LAMMPS_ROOT = pathlib.Path(__file__).resolve().parents[1] / "lammps_inputs"


def _engine_with_plugin(extra=()) -> Engine:
    """The tiny granular bed (tests/conftest.py) with LAMMPS's default thermo style ("one":
    step temp epair emol etotal press), the plugin loaded and its field communication set up."""
    from fixes.plugin import ensure_built, load_command

    eng = Engine()
    eng.commands(granular_lines(thermo="one") + list(extra))
    eng.command("run 300")
    path = ensure_built(eng.comm)
    eng.command(load_command(path))
    eng.field_comm(lambda: path)
    eng.run(10, pre=True)
    return eng


def _by_tag(eng: Engine) -> dict:
    order = np.argsort(eng.tags())
    return {name: eng.atoms(name)[order].copy() for name in ("x", "v", "omega", "f")}


def test_pass_after_restore_prints_the_checkpoints_thermo_without_a_set_up():
    """After a restore, ``run 0 pre no`` computes the thermo line of the checkpoint's step: its
    values (pe and press from the restored tallies) equal what LAMMPS computed at that step
    when it was first reached, exactly; the re-run repeats the first run bitwise per atom id
    and no set-up ran for it."""
    with _engine_with_plugin() as eng:
        cp = eng.checkpoint()
        at_checkpoint = eng.thermo_now()
        assert cp.tallies is not None and at_checkpoint["Press"] != 0.0   # the bed touches its walls
        eng.run(20)
        first = _by_tag(eng)
        eng.restore(cp)
        eng.run(0)                     # LAMMPS's thermo line of the restored step, nothing else
        assert eng.thermo_now() == at_checkpoint
        eng.run(20)
        again = _by_tag(eng)
        for name, values in first.items():
            assert np.array_equal(again[name], values), name
        assert eng.setups_for_tallies == 0


@pytest.mark.parametrize("extra", [["fix_modify gravity energy yes"],
                                   ["compute pairs all pair granular", "thermo_style custom step pe c_pairs"]],
                         ids=["fix-energy", "compute-pair"])
def test_thermo_reading_more_than_the_pair_tallies_still_sets_up(monkeypatch, extra):
    """A fix adding its energy to the thermo (fix_modify gravity energy yes), or a compute pair
    (it reads a hybrid's sub-style), is more than the pair style's tallies say: the checkpoint
    keeps none, and every pass after a restore sets up (the first one learns it by LAMMPS's
    refusal, the later ones go straight there)."""
    refused = []
    command = engine_module.Engine.command

    def counted(self, line):
        try:
            return command(self, line)
        except LammpsError as err:
            refused.append(str(err))
            raise

    monkeypatch.setattr(engine_module.Engine, "command", counted)
    with _engine_with_plugin(extra) as eng:
        for _ in range(3):
            cp = eng.checkpoint()
            assert cp.tallies is None
            eng.run(5)
            eng.restore(cp)
            eng.run(5)
        assert eng.setups_for_tallies == 3
        assert len(refused) == 1 and "was not tallied on needed timestep" in refused[0]


def _scene_script(work: pathlib.Path) -> pathlib.Path:
    """in.bench_softbond with a full-precision dump every 75 steps, written into ``work``."""
    script = work / "in.scene"
    text = (LAMMPS_ROOT / "in.bench_softbond").read_text()
    script.write_text(text.replace("thermo          100\n", "thermo          100\ndump frames all custom 75 "
                                   "frames.dump id x y z vx vy vz fx fy fz d_temperature\n"
                                   "dump_modify frames sort id format float %.17g\n"))
    return script


SCENE_VARIABLES = [["pour_time", "0.1"], ["compact_time", "0.2"]]


def _scene_run(work: pathlib.Path, monkeypatch, saved: bool) -> tuple[dict, int]:
    """in.bench_softbond (128 spheres, softening and bonds: two passes a window, LAMMPS's
    default thermo style) with a full-precision dump; ``saved`` False: the checkpoints keep no
    tallies (the former path: a set-up before every pass after a restore). Returns the output
    files' lines (log.lammps without its timing lines, the run's folder named WORK) and the set-ups run for the tallies."""
    from coupler.runner import Runner

    work.mkdir()
    script = _scene_script(work)
    if not saved:
        monkeypatch.setattr(field_comm.FieldComm, "tallies", lambda self, saved=None: None)
    engines = []
    init = engine_module.Engine.__init__

    def kept(self, *args, **kwargs):
        init(self, *args, **kwargs)
        engines.append(self)

    monkeypatch.setattr(engine_module.Engine, "__init__", kept)
    assert Runner(script, work / "run", variables=SCENE_VARIABLES, quiet=True, progress=False).execute() == 0
    monkeypatch.undo()
    summary = json.loads((work / "run" / "summary.json").read_text())
    assert summary["setups_for_thermo"] == engines[0].setups_for_tallies
    out = {}
    for name in ("frames.dump", "coupling.csv", "log.lammps"):
        lines = (work / "run" / name).read_text().splitlines()
        out[name] = [line.replace(str(work), "WORK") for line in lines
                     if not any(clock in line for clock in ("Loop time", "CPU = ", "Total wall time"))]
    return out, engines[0].setups_for_tallies


def test_default_thermo_scene_outputs_bitwise_with_one_set_up_per_run_less_per_pass(tmp_path, monkeypatch):
    """The same default-thermo scene with and without the checkpoints' tallies: dumps (17
    digits), coupling.csv and the thermo lines equal character for character, and the set-ups
    for the tallies go from one per pass after a restore to none."""
    former, former_setups = _scene_run(tmp_path / "former", monkeypatch, saved=False)
    now, setups = _scene_run(tmp_path / "now", monkeypatch, saved=True)
    assert former_setups >= 20 and setups == 0
    assert any(line.split()[:2] == ["Step", "Temp"] for line in now["log.lammps"])   # the default style
    for name in now:
        assert now[name] == former[name], name


def _frames(path: pathlib.Path) -> np.ndarray:
    """The dump's atom rows (id x y z vx vy vz fx fy fz temperature), all frames, in file order."""
    rows = [line.split() for line in path.read_text().splitlines()]
    return np.array([row for row in rows if len(row) == 11 and row[0].isdigit()], dtype=float)


def test_two_ranks_run_the_default_thermo_scene_without_set_ups_for_the_tallies(tmp_path):
    """The scene on 2 ranks (processors 2 1 1): no set-up for the tallies on either rank, and
    the dumps agree per atom id with the former path's (a set-up before every pass after a
    restore) to 1e-9 of each quantity's scale: the former set-up re-sorted the atoms and
    rebuilt the lists, so the force sums' order may differ (round-off, grown over 60 windows;
    here the dumps are bitwise equal, a longer run of it differed in a few last digits of
    coupling.csv), and 1e-9 is issue 16's tolerance for 1 vs 2 ranks."""
    out = tmp_path / "mpi.json"
    proc = subprocess.run([str(MPIRUN), "-np", "2", sys.executable, __file__, "--mpi", str(tmp_path)],
                          env=subprocess_env(), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(out.read_text())
    assert result["former"] == [result["former"][0]] * 2 and result["former"][0] >= 20
    assert result["now"] == [0, 0]
    former, now = _frames(tmp_path / "former" / "frames.dump"), _frames(tmp_path / "now" / "frames.dump")
    assert np.array_equal(former[:, 0], now[:, 0])   # the same atoms, frames and order (sort id)
    for columns in (slice(1, 4), slice(4, 7), slice(7, 10), slice(10, 11)):
        scale = np.abs(former[:, columns]).max()
        assert np.abs(now[:, columns] - former[:, columns]).max() <= 1e-9 * scale, columns


def _mpi_main(folder: pathlib.Path) -> None:
    """Under mpirun: the scene on 2 ranks without (former) and with (now) the checkpoints'
    tallies; rank 0 writes each run's set-ups for the tallies per rank to folder/mpi.json."""
    from mpi4py import MPI

    from coupler.runner import Runner

    comm = MPI.COMM_WORLD
    script = folder / "in.scene"
    if comm.Get_rank() == 0:
        text = _scene_script(folder).read_text()
        script.write_text(text.replace("units           si", "units           si\nprocessors      2 1 1"))
    comm.Barrier()
    saving, result = field_comm.FieldComm.tallies, {}
    init = engine_module.Engine.__init__
    for name in ("former", "now"):
        field_comm.FieldComm.tallies = saving if name == "now" else (lambda self, saved=None: None)
        engines = []

        def kept(self, *args, **kwargs):
            init(self, *args, **kwargs)
            engines.append(self)

        engine_module.Engine.__init__ = kept
        runner = Runner(script, folder / name, variables=SCENE_VARIABLES, comm=comm, quiet=True, progress=False)
        if runner.execute() != 0:
            comm.Abort(1)
        engine_module.Engine.__init__ = init
        result[name] = comm.allgather(engines[0].setups_for_tallies)
    if comm.Get_rank() == 0:
        (folder / "mpi.json").write_text(json.dumps(result))


if __name__ == "__main__" and sys.argv[1:2] == ["--mpi"]:
    _mpi_main(pathlib.Path(sys.argv[2]))
