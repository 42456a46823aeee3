"""fix sinter/bond: adhesive bonds (eq 18-19) in real coupled LAMMPS runs, 1 and 2 ranks.

A chain of spheres starts at rest at the overlap where the paper's contact law (K = 1e7 N/m^2,
p = 2, eq 2-3 and 7-12) balances a press force exactly: every contact has |eps| = 0.04 > eps*,
so the bonds form in the initial (accepted) state with the neck area A0 = pi (R^2 - d0^2/4).
Then the press is replaced by a pull. Separated, a bond alone carries the pull, so at rest
K_b eps^p A0 = F_pull: eps = (F_pull / (K_b A0))^(1/p), a closed form.
"""
from __future__ import annotations

import csv
import json
import math
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from conftest import run_script_in_process

R = 0.075
K_CONTACT = 1e7
K_BOND = 1e6
EPS_PRESS = 0.04              # |eps| of every contact at the start (> EPS_STAR)
EPS_STAR = 0.02
RUPTURE = 0.05
D0 = 2 * R * (1 - EPS_PRESS)
NECK = math.pi * (R * R - D0 * D0 / 4)       # eq 7-12 for equal radii
PRESS = K_CONTACT * EPS_PRESS**2 * NECK      # eq 2 at the starting overlap
MASS = 2000 * 4 / 3 * math.pi * R**3
PULL_TIME = 5.0               # s of pulling (5000 steps)
# At rest the strain is the closed form to round-off; with 1.1 x critical damping of the chain's
# slowest mode the approach decays at 0.64 x its frequency (>= 4 /s here), by > e^-20 in
# PULL_TIME, so 1e-6 (the acceptance line) is met with margin.
SETTLED_RTOL = 1e-6
# 1 vs 2 ranks: the decomposition only reorders force sums; round-off far below this
DECOMPOSITION_RTOL = 1e-9
MPIRUN = pathlib.Path(sys.executable).with_name("mpirun")


def pull_for_strain(eps):
    return K_BOND * eps**2 * NECK


def drag_for(n, eps=0.8 * RUPTURE, s=1.0):
    """fix viscous gamma (N s/m): 1.1 x critical for the slowest mode of the bonded chain of n - 1
    free spheres (fixed-free chain, bond stiffness dF/dd at strain eps)."""
    stiffness = 2 * K_BOND * s * NECK * eps / (2 * R)
    slowest = 2 * math.sqrt(stiffness / MASS) * math.sin(math.pi / (2 * (2 * (n - 1) + 1)))
    return 1.1 * 2 * MASS * slowest


def chain_script(n, pull, eps_star=EPS_STAR, processors="* * *", comm_cutoff=None, bond_args="", drag=None):
    """n spheres along x, the first held; the last pressed, then pulled with ``pull`` N."""
    x0 = -(n - 1) * D0 / 2
    atoms = "\n".join(f"create_atoms 1 single {x0 + k * D0!r} 0.0 0.0 units box" for k in range(n))
    return f"""
units si
atom_style sphere
atom_modify map array
boundary f f f
processors {processors}
region box block -0.6 0.6 -0.3 0.3 -0.3 0.3 units box
create_box 1 box
{atoms}
set group all diameter {2 * R!r}
set group all density 2000
group held id 1
group free subtract all held
group last id {n}
{physics(eps_star, comm_cutoff, bond_args, drag or drag_for(n))}
fix press last addforce -{PRESS!r} 0.0 0.0
run 100
unfix press
{pull_phase(pull)}"""


def physics(eps_star=EPS_STAR, comm_cutoff=None, bond_args="", drag=None):
    """Everything a restart file does not keep: pair style, fixes, communication, sinter lines."""
    cutoff = f" cutoff {comm_cutoff}" if comm_cutoff else ""
    return f"""comm_modify vel yes{cutoff}
pair_style granular/soften
pair_coeff * * zohdi {K_CONTACT} 0.1 2.0 damping coeff_restitution tangential linear_nohistory 1.0 0.1
fix integrate free nve/sphere
fix drag free viscous {drag or drag_for(2)!r}
timestep 1e-3
fix glue all sinter/bond eps_star {eps_star} K_b {K_BOND} p 2 rupture {RUPTURE} {bond_args}
sinter/stagger dt_max 0.05"""


def pull_phase(pull):
    return f"""fix pull last addforce {pull!r} 0.0 0.0
run {round(PULL_TIME / 1e-3)}
write_dump all custom final.dump id x y z modify sort id format float %.17g
"""


def run_script(tmp_path, text, name="in.test"):
    return run_script_in_process(tmp_path, text, name)


def run_ranks(tmp_path, text, ranks, name="in.test"):
    script = tmp_path / name
    script.write_text(text)
    out = tmp_path / f"out{ranks}"
    command = [str(MPIRUN), "-np", str(ranks), sys.executable, "-m", "coupler", "run", str(script),
               "--out", str(out), "--quiet"]
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(pathlib.Path(__file__).resolve().parents[1]))
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
    return done, json.loads((out / "summary.json").read_text()), out


def strains(out_dir):
    x = np.loadtxt(out_dir / "final.dump", skiprows=9, ndmin=2)[:, 1]
    return (np.diff(x) - 2 * R) / (2 * R)


def test_bonded_pair_holds_a_pull_at_the_closed_form_strain(tmp_path):
    eps_hold = 0.8 * RUPTURE
    status, summary, _ = run_script(tmp_path, chain_script(2, pull_for_strain(eps_hold)))
    assert status == 0, summary["exit"]
    assert (summary["bonds"], summary["bonds_formed"], summary["bonds_ruptured"]) == (1, 1, 0)
    assert strains(tmp_path / "out") == pytest.approx([eps_hold], rel=SETTLED_RTOL)
    # the bond force is compiled code in LAMMPS's force loop: no Python force callback
    log = (tmp_path / "out" / "log.lammps").read_text()
    assert "SINTER/BONDS" in log and "pf/callback" not in log and "forces" not in summary["timings"]


def test_unbonded_pair_is_pulled_apart(tmp_path):
    """eps_star above the contact's overlap: no bond forms and the same pull separates the pair."""
    status, summary, _ = run_script(tmp_path, chain_script(2, pull_for_strain(0.8 * RUPTURE), eps_star=0.5))
    assert status == 0, summary["exit"]
    assert summary["bonds_formed"] == 0
    # free drift at F/c for 5 s opens a gap far beyond the bonded strain 0.04
    assert strains(tmp_path / "out")[0] > 5 * RUPTURE


def test_bond_ruptures_beyond_the_set_strain(tmp_path):
    """A pull whose holding strain would be 1.25 x the rupture strain breaks the bond (the 0.8 x
    pull above holds): the rupture happens at the set strain, within that bracket."""
    status, summary, _ = run_script(tmp_path, chain_script(2, pull_for_strain(1.25 * RUPTURE)))
    assert status == 0, summary["exit"]
    assert (summary["bonds"], summary["bonds_formed"], summary["bonds_ruptured"]) == (0, 1, 1)
    assert strains(tmp_path / "out")[0] > 5 * RUPTURE
    with open(tmp_path / "out" / "coupling.csv") as handle:
        bonds = [int(row["bonds"]) for row in csv.DictReader(handle)]
    assert bonds[0] == 1 and bonds[-1] == 0 and sorted(bonds, reverse=True) == bonds


def test_softened_bond_holds_at_a_larger_strain(tmp_path):
    """soften ID: K_b(theta) = K_b s with s = 1 - 300/500 = 0.4 for both spheres, so the holding
    strain grows by 1/sqrt(0.4) (p = 2)."""
    s = 1 - 300.0 / 500.0
    eps_hold = 0.8 * RUPTURE
    drag = drag_for(2, eps_hold, s)
    text = chain_script(2, pull_for_strain(eps_hold) * s, bond_args="soften soft", drag=drag).replace(
        "fix glue", "fix heat all sinter/thermal temperature 300 capacity 100 conductivity 0\n"
        "fix soft all sinter/soften law zohdi theta_star 500\nfix glue")
    # the contacts soften too: start at the softened law's equilibrium for the same overlap
    text = text.replace(f"addforce -{PRESS!r}", f"addforce -{PRESS * s!r}")
    status, summary, _ = run_script(tmp_path, text)
    assert status == 0, summary["exit"]
    assert summary["bonds"] == 1
    assert strains(tmp_path / "out") == pytest.approx([eps_hold], rel=SETTLED_RTOL)


def test_bond_state_round_trip_and_restart(tmp_path):
    """state()/load_state() keep the bond list; a run resumed from write_restart (LAMMPS restart +
    coupler state) keeps its bonds and they hold the pull at the closed-form strain."""
    from coupler.errors import Where
    from fixes.fix_bond import BondFix

    n = 3
    first = chain_script(n, pull_for_strain(0.8 * RUPTURE)).split("unfix press")[0] + "write_restart half.restart\n"
    status, summary, runner = run_script(tmp_path, first, "in.first")
    assert status == 0, summary["exit"]
    assert summary["bonds"] == n - 1
    fx = next(f for f in runner.scene.fixes if f.style == "bond")
    state = json.loads(json.dumps(fx.state()))
    copy = BondFix("glue", "all", f"eps_star {EPS_STAR} K_b {K_BOND}".split(), Where("t", 1))
    copy.load_state(state)
    assert copy.state() == fx.state()
    np.testing.assert_array_equal(copy.mechanics_inputs(), fx.mechanics_inputs())
    np.testing.assert_allclose(copy.area, NECK, rtol=1e-14)

    resumed = (f"read_restart {tmp_path / 'out' / 'half.restart'}\n{physics(drag=drag_for(n))}\n"
               f"{pull_phase(pull_for_strain(0.8 * RUPTURE))}")
    second = tmp_path / "second"
    second.mkdir()
    status, summary, _ = run_script(second, resumed, "in.second")
    assert status == 0, summary["exit"]
    assert (summary["bonds"], summary["bonds_formed"], summary["bonds_ruptured"]) == (n - 1, n - 1, 0)
    np.testing.assert_allclose(strains(second / "out"), 0.8 * RUPTURE, rtol=SETTLED_RTOL)


def test_two_ranks_bond_across_the_boundary(tmp_path):
    """Four spheres along x split 2 | 2 between ranks: the middle bond spans the boundary and each
    rank adds its force to its own atom only (partner from the ghosts). Same bonds and strains as
    one rank, and the closed form in every bond of the pulled chain."""
    text = chain_script(4, pull_for_strain(0.8 * RUPTURE), processors="* 1 1", comm_cutoff=0.2)
    one, summary1, out1 = run_ranks(tmp_path, text, 1)
    two, summary2, out2 = run_ranks(tmp_path, text, 2)
    assert one.returncode == 0 and two.returncode == 0, one.stderr + two.stderr
    assert summary2["ranks"] == 2
    assert summary1["bonds"] == summary2["bonds"] == 3
    assert summary2["bonds_ruptured"] == 0
    np.testing.assert_allclose(strains(out2), strains(out1), rtol=DECOMPOSITION_RTOL)
    np.testing.assert_allclose(strains(out2), 0.8 * RUPTURE, rtol=SETTLED_RTOL)


def test_two_ranks_ghost_cutoff_too_short_is_a_script_error(tmp_path):
    """Default ghost cutoff = pair cutoff 2R + skin 0.001 m < 2R (1 + rupture): stop before step 1."""
    text = chain_script(4, pull_for_strain(0.8 * RUPTURE), processors="* 1 1")
    done, summary, _ = run_ranks(tmp_path, text, 2)
    assert done.returncode == 2
    line = next(k for k, l in enumerate(text.splitlines(), 1) if l.startswith("fix glue"))
    assert summary["exit"].startswith(f"{tmp_path / 'in.test'}:{line}:")
    assert "comm_modify cutoff" in summary["exit"]
    assert summary["coupling_steps"] == 0


@pytest.mark.parametrize("args, message", [
    ("K_b 1e6", "missing keyword eps_star"),
    ("eps_star 0.02", "missing keyword K_b"),
    ("eps_star 0.02 K_b 1e6 rupture -1", "rupture must be > 0"),
    ("eps_star 0.02 K_b 1e6 soften nothere", "no fix nothere sinter/soften"),
    ("eps_star 0.02 K_b 1e6 glue 3", "unknown keyword 'glue'"),
])
def test_bad_bond_syntax_is_a_script_error(tmp_path, args, message):
    text = chain_script(2, 1.0).replace(f"eps_star {EPS_STAR} K_b {K_BOND} p 2 rupture {RUPTURE} ", args)
    status, summary, _ = run_script(tmp_path, text)
    assert status == 2
    assert message in summary["exit"]


# ---- the bond fix on a LAMMPS instance, hook by hook ---------------------------------------
# The force is a handful of floating-point operations on the positions: closed forms agree to a
# few ulps.
FORCE_RTOL = 1e-12


def two_sphere_engine(boundary="f f f", x_lo=-0.072, x_hi=0.072, box=(-0.6, 0.6)):
    from coupler.engine import Engine
    from fixes.plugin import ensure_built, load_command

    eng = Engine()
    eng.command(load_command(ensure_built(eng.comm)))
    eng.commands([
        "units si", "atom_style sphere", "atom_modify map array", f"boundary {boundary}", "comm_modify vel yes",
        f"region box block {box[0]} {box[1]} -0.3 0.3 -0.3 0.3 units box", "create_box 1 box",
        f"create_atoms 1 single {x_lo!r} 0 0 units box", f"create_atoms 1 single {x_hi!r} 0 0 units box",
        f"set group all diameter {2 * R!r}", "set group all density 2000",
        "pair_style granular/soften",
        f"pair_coeff * * zohdi {K_CONTACT} 0.1 2.0 damping coeff_restitution tangential linear_nohistory 1.0 0.1",
        "fix integrate all nve/sphere", "timestep 1e-4"])
    eng.define_contact_computes()
    eng.command("run 0 post no")
    return eng


def hook_context(eng, iteration=1):
    """The context a fix's hooks are handed (coupler/api.py), at the engine's positions."""
    from coupler.api import Context
    from coupler.coupling.settings import StaggerSettings
    from coupler.graph import build_graph

    graph = build_graph(eng)
    return Context(eng, StaggerSettings(), 1e-4, iteration, graph=graph, last_graph=graph,
                   build_graph=lambda: build_graph(eng))


def bonded(eng, args=f"eps_star {EPS_STAR} K_b {K_BOND} rupture {RUPTURE}"):
    from coupler.errors import Where
    from fixes.fix_bond import BondFix

    fx = BondFix("glue", "all", args.split(), Where("test", 1))
    fx.declare(eng)
    fx.setup(hook_context(eng))
    return fx


def set_x(eng, tag, value):
    x = eng.atoms("x")
    x[eng.tags() == tag, 0] = value


def bond_force(eng, fx):
    """One force evaluation by LAMMPS (run 0): the plugin's SINTER/BONDS fix adds the bond
    forces in its post_force; the pair is apart (no contact force), nothing else acts."""
    eng.command("run 0 post no")
    return np.array(eng.atoms("f"))[np.argsort(eng.tags())]


@pytest.mark.parametrize("periodic", [False, True], ids=["walls", "across_periodic_boundary"])
def test_force_is_eq_18_19_along_the_line_of_centres(periodic):
    """F = K_b eps^2 A0 pulling the pair together, equal and opposite; across a periodic boundary
    the minimum image gives the same force (the partner is a periodic image)."""
    if periodic:   # the pair straddles x = +-0.6: centres 0.144 apart through the boundary
        eng = two_sphere_engine("p f f", x_lo=-0.6 + 0.072, x_hi=0.6 - 0.072)
    else:
        eng = two_sphere_engine()
    with eng:
        fx = bonded(eng)
        assert fx.count == 1
        np.testing.assert_allclose(fx.area, NECK, rtol=FORCE_RTOL)
        stretch = 0.03
        gap = 2 * R * (1 + stretch)
        set_x(eng, 2, (0.6 - 0.072) if periodic else (-0.072 + gap))
        if periodic:
            set_x(eng, 1, 0.6 - 0.072 + gap - 1.2)
        f = bond_force(eng, fx)
    magnitude = K_BOND * stretch**2 * NECK
    sign = -1.0 if periodic else 1.0   # through the boundary atom 1 sits "above" atom 2
    np.testing.assert_allclose(f[:, 0], [sign * magnitude, -sign * magnitude], rtol=FORCE_RTOL)
    np.testing.assert_array_equal(f[:, 1:], 0.0)


def test_ruptures_are_forgotten_on_rerun_and_reject_and_committed_on_accept():
    with two_sphere_engine() as eng:
        fx = bonded(eng)
        stretched = -0.072 + 2 * R * (1 + 1.1 * RUPTURE)
        # iteration 1 stretches the pair past the rupture strain; the window's mechanics re-runs
        set_x(eng, 2, stretched)
        fx.before_mechanics(hook_context(eng, 1))
        assert np.all(bond_force(eng, fx) == 0.0) and fx.broken.all()
        set_x(eng, 2, 0.072)     # iteration 2 (re-run from the checkpoint) does not stretch it
        fx.before_mechanics(hook_context(eng, 2))
        assert bond_force(eng, fx)[1, 0] != 0.0 and not fx.broken.any()
        eng.command("run 0 post no")
        fx.accept(hook_context(eng, 2))
        assert (fx.count, fx.ruptured) == (1, 0)
        # a rejected window forgets its rupture
        set_x(eng, 2, stretched)
        fx.before_mechanics(hook_context(eng, 1))
        bond_force(eng, fx)
        fx.reject(hook_context(eng, 0))
        assert not fx.broken.any() and fx.count == 1
        # an accepted one commits it (the accepted state's contacts: LAMMPS's, after a set-up)
        fx.before_mechanics(hook_context(eng, 1))
        bond_force(eng, fx)
        eng.command("run 0 post no")
        fx.accept(hook_context(eng, 1))
        assert (fx.count, fx.formed, fx.ruptured) == (0, 1, 1)
        assert np.all(bond_force(eng, fx) == 0.0)


def numpy_bond_forces(x, tags, s, fx) -> np.ndarray:
    """The bond forces as the numpy implementation computed them before issue 17 moved them
    into the plugin (fixes/fix_bond.py mechanics_force, through fix external), same operations
    in the same order: per atom (sorted by tag) the sum over its bonds, lower-tag ends first."""
    lookup = {int(t): k for k, t in enumerate(tags)}
    ia = np.array([lookup[int(t)] for t in fx.tag_i])
    ib = np.array([lookup[int(t)] for t in fx.tag_j])
    dx = np.take(x, ia, axis=0) - np.take(x, ib, axis=0)
    d = np.sqrt(np.einsum("ij,ij->i", dx, dx))
    eps = (d - fx.radius_sum) / fx.radius_sum
    magnitude = fx.stiffness * fx.area * (eps * eps)
    magnitude *= 2.0 * s[ia] * s[ib] / (s[ia] + s[ib])
    scale = np.divide(magnitude, d, out=np.zeros_like(d), where=d > 0.0)
    pull_on_b = dx * scale[:, None]
    target, force = np.concatenate([ia, ib]), np.concatenate([pull_on_b, pull_on_b])
    force[:len(ia)] *= -1.0
    out = np.zeros((len(tags), 3))
    for k in range(3):
        out[:, k] += np.bincount(target, weights=force[:, k], minlength=len(tags))
    return out[np.argsort(tags)]


def test_plugin_bond_forces_equal_the_numpy_implementation_bitwise():
    """A cube of 8 spheres bonded along its 12 edges (3 bonds per sphere), stretched unevenly,
    random softening factors: the compiled bond forces of fix SINTER/BONDS equal, bit for bit,
    the numpy implementation they replace (and no fix external is involved)."""
    from coupler.engine import Engine
    from fixes.plugin import ensure_built, load_command

    rng = np.random.default_rng(17)
    spacing = 2 * R * (1 - EPS_PRESS)
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=float) * spacing
    points = corners.tolist()
    with Engine() as eng:
        eng.command(load_command(ensure_built(eng.comm)))
        eng.commands(["units si", "atom_style sphere", "atom_modify map array", "boundary f f f",
                      "comm_modify vel yes", "region box block -1 1 -1 1 -1 1 units box", "create_box 1 box"]
                     + [f"create_atoms 1 single {c[0]!r} {c[1]!r} {c[2]!r} units box" for c in points]
                     + [f"set group all diameter {2 * R!r}", "set group all density 2000",
                        "fix stiffness all property/atom d_stiffness ghost yes", "set group all d_stiffness 1.0",
                        "pair_style granular/soften",
                        f"pair_coeff * * zohdi {K_CONTACT} 0.1 2.0 damping coeff_restitution tangential "
                        "linear_nohistory 1.0 0.1", "timestep 1e-4"])
        eng.define_contact_computes()
        eng.command("run 0 post no")
        from coupler.errors import Where
        from fixes.fix_bond import BondFix

        fx = BondFix("glue", "all", f"eps_star {EPS_STAR} K_b {K_BOND} rupture 0.5 soften s".split(),
                     Where("test", 1))
        fx.soften_id = "s"
        fx.declare(eng)
        graph = hook_context(eng).graph
        fx.form_bonds(graph)
        assert fx.count == 12
        assert fx.form_bonds(graph) == 0   # every touching pair is bonded already
        keep = np.arange(12) % 3 != 0      # forget 4 bonds: exactly those form again
        dropped = set(zip(fx.tag_i[~keep].tolist(), fx.tag_j[~keep].tolist()))
        fx.tag_i, fx.tag_j, fx.area, fx.radius_sum = (fx.tag_i[keep], fx.tag_j[keep], fx.area[keep],
                                                      fx.radius_sum[keep])
        assert fx.form_bonds(graph) == 4 and fx.count == 12
        assert set(zip(fx.tag_i[-4:].tolist(), fx.tag_j[-4:].tolist())) == dropped
        # stretch: the cube grows to 1.06 x 2R spacing, each sphere jittered by up to 2 mm
        order = np.argsort(eng.tags())
        x = eng.atoms("x")
        x[order] = corners * (2 * R * 1.06 / spacing) + rng.uniform(-0.002, 0.002, (8, 3))
        eng.field("stiffness")[order] = rng.uniform(0.2, 1.0, 8)
        tags = eng.tags().copy()
        s = np.array(eng.field("stiffness"))
        expected = numpy_bond_forces(np.array(eng.atoms("x")), tags, s, fx)
        eng.command("run 0 post no")
        got = np.array(eng.atoms("f"))[np.argsort(eng.tags())]
        assert not eng._lmp.has_id("fix", "sinter_forces")
    assert np.abs(expected).min() > 0.0
    np.testing.assert_array_equal(got, expected)


def test_plugin_bond_forces_follow_atoms_renumbered_during_a_run():
    """The bond fix looks the bonds' ends up only after a neighbour build (fix_sinter_bonds.cpp):
    a run that re-neighbours and re-sorts the atoms on every step (`atom_modify sort 1`,
    `neigh_modify every 1 check no`) renumbers them under the fix; the last step's forces still
    equal, bit for bit, the numpy implementation at the final positions, per atom id."""
    from coupler.engine import Engine
    from coupler.errors import Where
    from fixes.fix_bond import BondFix
    from fixes.plugin import ensure_built, load_command

    rng = np.random.default_rng(5)
    spacing = 2 * R * (1 - EPS_PRESS)
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=float) * spacing
    with Engine() as eng:
        eng.command(load_command(ensure_built(eng.comm)))
        eng.commands(["units si", "atom_style sphere", "atom_modify map array sort 1 0.02", "boundary f f f",
                      "comm_modify vel yes", "neighbor 0.01 bin", "neigh_modify every 1 delay 0 check no",
                      "region box block -1 1 -1 1 -1 1 units box", "create_box 1 box"]
                     + [f"create_atoms 1 single {c[0]!r} {c[1]!r} {c[2]!r} units box" for c in corners.tolist()]
                     + [f"set group all diameter {2 * R!r}", "set group all density 2000",
                        "fix stiffness all property/atom d_stiffness ghost yes", "set group all d_stiffness 1.0",
                        "pair_style granular/soften",
                        f"pair_coeff * * zohdi {K_CONTACT} 0.1 2.0 damping coeff_restitution tangential "
                        "linear_nohistory 1.0 0.1", "fix integrate all nve/sphere", "timestep 1e-4"])
        eng.define_contact_computes()
        eng.command("run 0 post no")
        fx = BondFix("glue", "all", f"eps_star {EPS_STAR} K_b {K_BOND} rupture 0.5 soften s".split(),
                     Where("test", 1))
        fx.soften_id = "s"
        fx.declare(eng)
        fx.form_bonds(hook_context(eng).graph)
        assert fx.count == 12
        # stretched (no contact force) and moving apart at random velocities: the spatial sort
        # permutes the atoms during the run
        order = np.argsort(eng.tags())
        eng.atoms("x")[order] = corners * (2 * R * 1.06 / spacing)
        eng.atoms("v")[order] = rng.uniform(-0.1, 0.1, (8, 3))   # the gap, 0.009 m, stays open
        eng.field("stiffness")[order] = rng.uniform(0.2, 1.0, 8)
        tags_before = eng.tags().copy()
        eng.command("run 200 post no")
        tags = eng.tags().copy()
        assert not np.array_equal(tags, tags_before)   # the atoms were renumbered
        expected = numpy_bond_forces(np.array(eng.atoms("x")), tags, np.array(eng.field("stiffness")), fx)
        got = np.array(eng.atoms("f"))[np.argsort(tags)]
    assert np.abs(expected).min() > 0.0
    np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("block", [257, 1 << 16])
def test_new_bonds_of_a_group_match_the_direct_formula_per_pair(monkeypatch, block):
    """form_bonds (blocks of contacts, tags only past eps*) against the whole-graph expression:
    the same pairs, neck areas (eq 7-12) and R_i + R_j bitwise, for a group holding half the
    tags and with bonds already in the list (skipped); blocks of 257 contacts or one block."""
    import fixes.fix_bond
    from mpi4py import MPI

    from coupler.errors import Where
    from coupler.graph import LocalGraph
    from fixes.fix_bond import BondFix
    from fixes.geometry import pair_contact_area

    rng = np.random.default_rng(16)
    n, m = 400, 3000
    radius = rng.uniform(0.05, 0.1, n)
    tag = rng.permutation(np.arange(1, n + 1)).astype(np.int64)
    i, j = rng.integers(0, n, m), rng.integers(0, n, m)
    i, j = i[i != j], j[i != j]
    distance = (radius[i] + radius[j]) * rng.uniform(0.9, 1.0, len(i))   # |eps| up to 0.1
    g = LocalGraph(nlocal=n, tag=tag, x=np.zeros((n, 3)), radius=radius, mass=np.ones(n),
                   type=np.ones(n, dtype=np.int64), i=i, j=j, distance=distance, walls={},
                   comm=MPI.COMM_SELF, exchange=None)
    monkeypatch.setattr(fixes.fix_bond, "_PAIR_BLOCK", block)
    fx = BondFix("glue", "all", f"eps_star {EPS_STAR} K_b {K_BOND}".split(), Where("test", 1))
    fx.members = np.zeros(n + 1, dtype=bool)
    fx.members[rng.choice(np.arange(1, n + 1), n // 2, replace=False)] = True
    fx.tag_i, fx.tag_j = np.array([tag[i[0]]]), np.array([tag[j[0]]])   # one bond in the list already
    fx.tag_i, fx.tag_j = np.minimum(fx.tag_i, fx.tag_j), np.maximum(fx.tag_i, fx.tag_j)
    fx.area, fx.radius_sum = np.array([1.0]), np.array([1.0])

    radius_sum = radius[i] + radius[j]
    overlap = (radius_sum - distance) / radius_sum
    ti, tj = tag[i], tag[j]
    want = (overlap > EPS_STAR) & fx.members[ti] & fx.members[tj]
    _, neck = pair_contact_area(radius[i], radius[j], distance)
    expected = {}
    for k in np.flatnonzero(want):
        key = (min(ti[k], tj[k]), max(ti[k], tj[k]))
        if key != (fx.tag_i[0], fx.tag_j[0]):
            expected.setdefault(key, (neck[k], radius_sum[k]))   # the first of duplicate pairs
    formed = fx.form_bonds(g)
    assert formed == len(expected) > 50
    got = {(a, b): (area, rs) for a, b, area, rs in zip(fx.tag_i[1:], fx.tag_j[1:], fx.area[1:], fx.radius_sum[1:])}
    assert got == expected
