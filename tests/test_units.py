"""Unit styles (coupler/units.py): the same coupled scene in si and in micro agrees per atom id
after conversion; the units table of the README is the declared one; every unit symbol is the
SI value its prefix says."""
from __future__ import annotations

import math
import pathlib
import re

import numpy as np
import pytest

from coupler import units
from coupler.runner import Runner
from conftest import read_dump

SCENE = pathlib.Path(__file__).parent / "scenes" / "in.units_bed"
README = pathlib.Path(__file__).resolve().parent.parent / "README.md"

# the scene's numbers in SI, with the dimension each is converted by; the sinter keywords take
# theirs from the fixes' own declarations (keyword_units), so a wrong declaration fails here
D = 50e-6
LAMMPS_SI = {"Lxy": (3 * 0.96 * D, "length"), "Lz": (4 * 0.96 * D, "length"), "a": (0.96 * D, "length"),
             "d": (D, "length"), "rho": (8900.0, "density"), "jitter": (0.02 * D, "length"),
             "skin": (0.2 * D, "length"), "E": (1e8, "pressure"), "zlo": (0.0, "length"),
             "zhi": (4 * 0.96 * D, "length"), "g": (9.81, "acceleration"), "dt": (2e-7, "time")}
SINTER_SI = {"J": ("electric", "electrode", 1e10), "sigma": ("electric", "sigma", 5.8e7),
             "C": ("thermal", "capacity", 385.0), "K": ("thermal", "conductivity", 400.0),
             "window": ("stagger", "dt dt_max dt_min", 1e-6)}


def declared_dimension(style_name: str, keyword: str) -> str:
    from coupler.coupling.settings import KEYWORD_UNITS
    from fixes.registry import styles

    rows = KEYWORD_UNITS if style_name == "stagger" else styles()[style_name].keyword_units
    return next(dim for kw, _, dim in rows if kw == keyword)


def run_in(style: str, out: pathlib.Path) -> dict:
    values = {name: units.from_si(v, dim, style) for name, (v, dim) in LAMMPS_SI.items()}
    for name, (fix, keyword, v) in SINTER_SI.items():
        values[name] = units.from_si(v, declared_dimension(fix, keyword), style)
    variables = [["style", style]] + [[name, repr(float(v))] for name, v in values.items()]
    status = Runner(SCENE, out, variables, quiet=True).execute()
    assert status == 0
    return read_dump_last(out / "dump.units.lammpstrj")


def read_dump_last(path: pathlib.Path) -> dict:
    text = path.read_text()
    last = text.rindex("ITEM: TIMESTEP")
    frame = path.with_suffix(".last")
    frame.write_text(text[last:])
    return read_dump(frame)


def test_si_and_micro_agree_per_atom(tmp_path):
    si = run_in("si", tmp_path / "si")
    micro = run_in("micro", tmp_path / "micro")
    assert np.array_equal(si["id"], micro["id"]) and len(si["id"]) == 36
    length = units.factor("length", "micro")
    # round-off only: the two runs do the same arithmetic on numbers scaled by powers of ten
    for axis in "xyz":
        assert np.max(np.abs(micro[axis] * length - si[axis])) <= 1e-10 * D
    assert np.max(np.abs(si["d_temperature"] - 300.0)) > 1.0, "the scene must heat up"
    assert np.max(np.abs(micro["d_temperature"] - si["d_temperature"])) <= 1e-10 * np.max(si["d_temperature"])
    current = micro["d_current"] * units.factor("current density", "micro")
    assert np.max(np.abs(si["d_current"])) > 0.0, "current must flow"
    assert np.max(np.abs(current - si["d_current"])) <= 1e-10 * np.max(np.abs(si["d_current"]))
    # a figure label and summary.json carry the style
    import json

    summary = json.loads((tmp_path / "micro" / "summary.json").read_text())
    assert summary["units"] == "micro"
    assert summary["post_fields"]["current"]["unit"] == "nA/um^2"
    # coupling.csv's header says each column's unit, and the numbers are in it: the micro run's
    # times and mean current, converted by the header's units, are the si run's (docs/coupling_csv.md)
    from coupler.coupling_csv import read_coupling_table

    headers = {style: (tmp_path / style / "coupling.csv").read_text().splitlines()[0].split(",")
               for style in ("si", "micro")}
    for style, time_unit, current_unit in (("si", "s", "A/m^2"), ("micro", "us", "nA/um^2")):
        assert {"step", f"time [{time_unit}]", f"dt [{time_unit}]", "err_r", "err_theta",
                f"current_mean [{current_unit}]", "theta_mean [K]"} <= set(headers[style]), headers[style]
    tables = {style: read_coupling_table(tmp_path / style / "coupling.csv") for style in ("si", "micro")}
    assert np.array_equal(tables["si"]["step"], tables["micro"]["step"]) and len(tables["si"]["step"]) >= 2
    np.testing.assert_allclose(tables["micro"]["time"] * units.factor("time", "micro"), tables["si"]["time"],
                               rtol=1e-12)
    np.testing.assert_allclose(tables["micro"]["current_mean"] * units.factor("current density", "micro"),
                               tables["si"]["current_mean"], rtol=1e-9)


@pytest.mark.parametrize("style", units.STYLES)
def test_unit_symbols_are_their_si_values(style):
    prefixes = {"": 1.0, "k": 1e3, "M": 1e6, "c": 1e-2, "m": 1e-3, "u": 1e-6, "n": 1e-9, "p": 1e-12,
                "f": 1e-15, "a": 1e-18, "z": 1e-21}
    si = {"g": 1e-3, "m": 1.0, "s": 1.0, "K": 1.0, "V": 1.0, "J": 1.0, "W": 1.0, "A": 1.0, "N": 1.0, "Pa": 1.0,
          "mol": 1.0, "deg": 1.0}
    special = {"erg": 1e-7, "erg/s": 1e-7, "dyn": 1e-5, "Ba": 0.1, "statV": 299.792458, "statA": 1e-7 / 299.792458}
    for quantity, symbol in units.SYMBOLS[style].items():
        if symbol in special:
            expected = special[symbol]
        else:
            prefix, base = re.fullmatch(r"(k|M|c|m|u|n|p|f|a|z)?(kg|g|m|s|K|V|J|W|A|N|Pa|mol|deg)", symbol).groups()
            expected = 1.0 if symbol == "kg" else prefixes[prefix or ""] * si[base]
        assert math.isclose(units.factor(quantity if quantity in units.DIMENSIONS else "1", style)
                            if quantity not in ("amount", "voltage", "current") else
                            _quantity_factor(quantity, style), expected, rel_tol=1e-12), (style, quantity, symbol)


def _quantity_factor(quantity, style):
    return {"amount": 1.0, "voltage": units.factor("voltage", style), "current": units.factor("current", style)}[quantity]


def test_labels_and_conversion():
    assert units.label("current density", "micro") == "nA/um^2"
    assert units.label("thermal conductivity", "cgs") == "erg/(s cm K)"
    assert units.label("1", "nano") == ""
    # 1 W/(m K) is 1e-3 nW/(um K) ... 1 nW/(um K) = 1e-9 W / 1e-6 m K = 1e-3 W/(m K)
    assert math.isclose(units.factor("thermal conductivity", "micro"), 1e-3)
    assert math.isclose(units.to_si(1.0, "specific heat capacity", "micro"), 1.0)   # fJ/pg = J/kg
    assert math.isclose(units.from_si(1e7, "pressure", "micro"), 1e4)


def test_readme_holds_the_declared_units_table():
    from coupler.units_table import readme_block

    assert readme_block() in README.read_text()


def test_materials_convert_by_their_dimension():
    from fixes.materials import load

    cu, cu_micro = load("copper"), load("copper").in_units("micro")
    assert math.isclose(cu_micro.value("density"), cu.value("density") * 1e-3)   # kg/m^3 -> pg/um^3
    temps, k = cu.table("thermal_conductivity")
    temps_micro, k_micro = cu_micro.table("thermal_conductivity")
    assert np.array_equal(temps, temps_micro) and np.allclose(k_micro, k * 1e3)   # W/(m K) -> nW/(um K)
