"""The README's canonical example is a real script: it must run as printed."""
import json
import re
import subprocess
import sys
from pathlib import Path
from coupler.coupling_csv import read_coupling_rows

ROOT = Path(__file__).resolve().parents[1]


def test_readme_example_runs(tmp_path):
    text = (ROOT / "README.md").read_text()
    block = re.search(r"```\n(# in\.example.*?)```", text, re.S).group(1)
    script = tmp_path / "in.example"
    script.write_text(block)
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "coupler", "run", str(script), "--out", str(out), "--quiet"],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit"] == "ok"
    assert summary["effects"] == ["current", "joule_heating", "conduction"]
    rows = read_coupling_rows(out / "coupling.csv")
    assert len(rows) > 100
    # what the example's comment promises: no current on the pour, current once the platen closes
    # the circuit (eq 42 between equal electrodes: J* on the touching cluster)
    assert float(rows[0]["current_mean"]) == 0.0 and float(rows[-1]["current_mean"]) > 0.0


def test_bundled_inputs_are_found_and_all_shipped():
    """`sinter study` and `sinter bench` find the scripts through coupler.inputs.bundled_inputs: the
    clone's lammps_inputs/ here, coupler/lammps_inputs/ after a non-editable install, which
    pyproject.toml's package-data must cover file by file (a file it missed would be absent from
    the wheel; .ci/run checks the installed commands from outside the clone)."""
    import fnmatch
    import tomllib

    from coupler.inputs import bundled_inputs

    folder = bundled_inputs()
    assert (folder / "in.zohdi2014").is_file()
    config = tomllib.loads((folder.parent / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert config["package-dir"]["coupler.lammps_inputs"] == "lammps_inputs"
    patterns = config["package-data"]["coupler.lammps_inputs"]
    for path in folder.iterdir():
        assert any(fnmatch.fnmatch(path.name, p) for p in patterns), f"{path.name} would not be installed"
