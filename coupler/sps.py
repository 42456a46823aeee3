"""Densification curves of an SPS run: ``python -m coupler.sps RUN_DIR`` (e.g. runs/sps_copper).

Reads RUN_DIR/coupling.csv of a scene with ``sinter/neck ... temperature v_PROGRAMME`` and
``sinter/measure`` (lammps_inputs/in.sps_copper) and writes RUN_DIR/densification.png (relative
density against temperature and against time) and RUN_DIR/densification.json:

- ``onset_temperature_K``: the programme temperature at which the relative density, during
  heating, first exceeds its value at the start of heating by ``ONSET_RISE`` (0.5 percentage
  points) -- the usual reading of a dilatometric onset;
- ``relative_density_start_of_heating``, ``relative_density_final``;
- ``kinetic_over_elastic_max``: the quasi-static check over the heating programme (from
  summary.json), < 1e-2 required;
- ``densification_measured`` = rho_final / rho_start_of_heating - 1 and
  ``densification_from_necks`` = 3 (s_final - s_start), s the ``approach_strain`` column (mean
  delta_s / (R_i + R_j) of the touching pairs): for an affine deformation of an isotropic contact
  fabric the volumetric strain is three times the mean contact shortening, so the two agree when
  the bed's shrinkage is the necks' centre approach (docs/sintering.md).

The figure has three panels: relative density against temperature, relative density and
temperature against time, and the quasi-static check (kinetic / elastic energy per window).

Relative density is the ``volume_fraction`` column: the particles' volume below the punch over
the die volume there. It conserves mass: a neck's centre approach moves material into the neck
(Coble's geometry), which the union volume of overlapping spheres (``solid_fraction``) would lose.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from coupler.coupling_csv import read_coupling_rows

ONSET_RISE = 0.005


def densification(run_dir: Path) -> dict:
    """Table and summary of one run folder (see the module docstring); writes the figure.

    Parameters
    ----------
    run_dir : pathlib.Path or str
        The run folder (coupling.csv, optionally summary.json).

    Returns
    -------
    dict
        onset_temperature_K (K, NaN if the density never rose by ONSET_RISE), onset_rise,
        relative_density_start_of_heating, relative_density_final, time_end_s (s),
        densification_measured, densification_from_necks (dimensionless; NaN without the
        approach_strain column), kinetic_over_elastic_max, kinetic_over_elastic_from (s) and
        wall_seconds (s) from summary.json (None if absent).
    """
    from coupler import plots

    run_dir = Path(run_dir)
    rows = read_coupling_rows(run_dir / "coupling.csv")
    time = np.array([float(r["time"]) for r in rows])
    temperature = np.array([float(r["neck_temperature"] or "nan") for r in rows])
    density = np.array([float(r["volume_fraction"] or "nan") for r in rows])
    strain = np.array([float(r.get("approach_strain") or "nan") for r in rows])
    energy = np.array([float(r.get("kinetic_over_elastic") or "nan") for r in rows])
    heating = np.flatnonzero(temperature > temperature[0])
    start = heating[0] - 1 if len(heating) else 0
    rho0 = float(density[start])
    risen = np.flatnonzero((density >= rho0 + ONSET_RISE) & (np.arange(len(density)) > start))
    onset = float(temperature[risen[0]]) if len(risen) else float("nan")
    summary = json.loads((run_dir / "summary.json").read_text()) if (run_dir / "summary.json").exists() else {}
    from coupler.units import STYLES, to_si

    # coupling.csv's times are in the run's unit style (us in micro): the figure and table use s
    time = to_si(time, "time", summary.get("units") if summary.get("units") in STYLES else "si")
    result = {"onset_temperature_K": onset, "onset_rise": ONSET_RISE, "relative_density_start_of_heating": rho0,
              "relative_density_final": float(density[-1]), "time_end_s": float(time[-1]),
              "densification_measured": float(density[-1] / rho0 - 1.0),
              "densification_from_necks": float(3.0 * (strain[-1] - strain[start])),
              "kinetic_over_elastic_max": summary.get("kinetic_over_elastic_max"),
              "kinetic_over_elastic_from": summary.get("kinetic_over_elastic_from"),
              "wall_seconds": summary.get("wall_seconds")}

    fig, (left, right, check) = plots.plt.subplots(1, 3, figsize=(15, 4))
    left.plot(temperature[start:], density[start:], "-")
    if np.isfinite(onset):
        left.axvline(onset, ls=":", color="grey")
        left.annotate(f"onset {onset:.0f} K", (onset, rho0), textcoords="offset points", xytext=(5, 10))
    left.set_xlabel("temperature θ (K)")
    left.set_ylabel("relative density")
    right.plot(time, density, "-", label="relative density")
    right.set_xlabel("time t (s)")
    right.set_ylabel("relative density")
    twin = right.twinx()
    twin.plot(time, temperature, "--", color="tab:red")
    twin.set_ylabel("temperature θ (K)", color="tab:red")
    checked = time >= (summary.get("kinetic_over_elastic_from") or 0.0)
    check.semilogy(time[checked], energy[checked], "-")
    check.axhline(1e-2, ls=":", color="tab:red")
    check.set_xlabel("time t (s)")
    check.set_ylabel("kinetic / elastic energy")
    check.set_title("quasi-static check (< 1e-2)")
    fig.tight_layout()
    plots.save(fig, run_dir / "densification.png")
    (run_dir / "densification.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def main(argv=None) -> int:
    """``python -m coupler.sps RUN_DIR``: print the densification summary as JSON.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: sys.argv[1:]); exactly one, RUN_DIR.

    Returns
    -------
    int
        Exit status: 0, or 2 for a wrong argument count.
    """
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m coupler.sps RUN_DIR", file=sys.stderr)
        return 2
    print(json.dumps(densification(Path(argv[0])), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
