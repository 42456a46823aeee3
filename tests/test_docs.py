"""Every document the code and the README cite resolves inside the repository (file and section),
and the licence is in place. Pure source inspection, well under a second.
"""
from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CODE_DIRS = ("coupler", "fixes")
# what the code cites: "docs/model.md sec. 6", "docs/design.md decision 4", "docs/design.md sec. 3"
REFERENCE = re.compile(r"docs/(?P<file>[a-z_]+\.md)(?: (?P<kind>sec\.|decision) (?P<num>\d+)(?:-(?P<num2>\d+))?)?")
STALE = re.compile(r"\b(?:MODEL|DESIGN)\.md\b|/work/|/home/")


def _sources():
    for folder in CODE_DIRS:
        for path in sorted((REPO / folder).rglob("*")):
            if path.suffix in (".py", ".cpp", ".h") and "__pycache__" not in path.parts:
                yield path
    yield REPO / "README.md"


def _anchors(doc: Path) -> dict[str, set[str]]:
    """Section numbers (``## N. Title``) and decision numbers (``N. **Title**``) of a document."""
    text = doc.read_text()
    return {"sec.": set(re.findall(r"^## (\d+)\.", text, re.M)),
            "decision": set(re.findall(r"^(\d+)\. \*\*", text, re.M))}


def test_every_document_reference_resolves_inside_the_repository():
    problems = []
    for path in _sources():
        text = path.read_text()
        for line_no, line in enumerate(text.splitlines(), start=1):
            where = f"{path.relative_to(REPO)}:{line_no}"
            if STALE.search(line):
                problems.append(f"{where}: reference outside the repository: {line.strip()}")
            for m in REFERENCE.finditer(line):
                doc = REPO / "docs" / m["file"]
                if not doc.exists():
                    problems.append(f"{where}: {m[0]}: no such file")
                    continue
                if m["kind"]:
                    numbers = [m["num"]] + ([m["num2"]] if m["num2"] else [])
                    missing = [n for n in numbers if n not in _anchors(doc)[m["kind"]]]
                    if missing:
                        problems.append(f"{where}: {m[0]}: {m['kind']} {', '.join(missing)} not in {m['file']}")
    assert not problems, "\n".join(problems)


def test_license_is_gpl2_or_later_and_named_in_pyproject():
    assert "GNU GENERAL PUBLIC LICENSE" in (REPO / "LICENSE").read_text()
    assert 'license = "GPL-2.0-or-later"' in (REPO / "pyproject.toml").read_text()




def test_coupling_csv_tables_are_the_declarations():
    """docs/coupling_csv.md lists every coupling.csv column with its SI unit as the code
    declares it: the coupler's own (coupler/stagger.py CORE_COLUMNS, the error and measure
    columns) and every fix's ``columns`` (name and ``unit``), in order."""
    from coupler.coupling_csv import coupling_units
    from coupler.stagger import CORE_COLUMNS
    from fixes.registry import styles

    text = (REPO / "docs" / "coupling_csv.md").read_text()

    def table(title):
        section = text[text.index(f"**{title}**"):]
        end = section.find("\n\n", section.index("|"))
        section = section[:end] if end > 0 else section
        return re.findall(r"^\| `([^`]+)` \| (\S+) \|", section, re.M)

    core = [(name, coupling_units([], "si").get(name) or "-") for name in CORE_COLUMNS]
    assert table("the coupler") == core + [("err_NAME", "-"), ("contacts", "-"), ("volume_fraction", "-"),
                                           ("solid_fraction", "-")]
    documented = [s for s, c in sorted(styles().items()) if c.columns]
    assert sorted(re.findall(r"^\*\*fix sinter/(\S+)\*\*", text, re.M)) == documented
    for style in documented:
        assert table(f"fix sinter/{style}") == [(c.name, c.unit or "-") for c in styles()[style].columns], style
