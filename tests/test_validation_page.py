"""docs/guide/validation.md and the table behind it, docs/data/validation_cases.csv.

* The page is what scripts/validation_page.py writes from the table (regenerated in memory).
* Every test the table names exists, down to its parametrized id (pytest's own collection).
* Every status is what the row's numbers say, recomputed here from the rule of its ``check``
  column, and every case a test asserts passes: the table cannot claim a pass it does not have.
* The table holds every case scripts/validation_table.py defines, and the paper's cases are
  the face-value rows of docs/data/reproduction_table.csv, mode for mode.
* The cheap cases (closed-form laws, bending energies, the ODE orders; a few seconds) are
  measured again and must agree with the table within the row's own tolerance.

After changing a case or the code it measures: ``python scripts/validation_table.py`` then
``python scripts/validation_page.py``.
"""
import csv
import importlib
import importlib.util
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

from helpers.examples import PAPER, load_example_module

ROOT = Path(__file__).resolve().parents[1]
TABLE = ROOT / "docs" / "data" / "validation_cases.csv"
PAGE = ROOT / "docs" / "guide" / "validation.md"
CHECKS = {"rel", "abs", "order", "mode"}
RECOMPUTED_AREAS = ("membrane law", "bending", "time stepping")


def _script(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod       # dataclasses look their module up while the class is made
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def rows():
    with open(TABLE, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def table_script():
    return _script("validation_table")


def _within(check, measured, reference, bound):
    """The comparison each ``check`` names (docs/guide/validation.md, "Deviation")."""
    m, r, b = float(measured), float(reference), float(bound)
    if check == "rel":
        return abs(m / r - 1) <= b
    if check == "abs":
        return abs(m - r) <= b
    assert check == "order", check
    return m > b


def test_page_is_generated_from_the_table(rows):
    page = _script("validation_page")
    assert PAGE.read_text() == page.render(rows), (
        "docs/guide/validation.md is stale: run python scripts/validation_page.py")


def test_every_row_is_complete(rows):
    assert rows
    for r in rows:
        assert r["check"] in CHECKS, r
        for k in ("area", "case", "quantity", "reference", "tolerance_basis", "test", "source"):
            assert r[k].strip(), (k, r)
        if r["check"] != "mode":
            assert all(math.isfinite(float(r[k])) for k in ("reference_value", "measured_value", "bound")), r
    keys = [(r["area"], r["case"], r["quantity"]) for r in rows]
    assert len(keys) == len(set(keys)), "two rows with the same area, case and quantity"


def test_every_named_test_exists(rows):
    names = sorted({r["test"] for r in rows})
    files = sorted({n.split("::")[0] for n in names})
    for n in names:
        path, func = n.split("::")
        module = importlib.import_module(Path(path).stem)
        assert callable(getattr(module, func.split("[")[0], None)), n
    # parametrized ids as pytest collects them (collection only: nothing runs)
    out = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", *files],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    collected = set(out.stdout.split())
    missing = [n for n in names if "[" in n and n not in collected]
    assert not missing, f"no such test ids: {missing}\n{out.stdout[-2000:]}{out.stderr[-2000:]}"


def test_every_status_is_what_the_numbers_say(rows):
    report = load_example_module(PAPER / "report.py")
    for r in rows:
        if r["check"] == "mode":
            if not r["measured_value"]:
                want = "not settled"
            else:
                want = "pass" if report._mode_agrees(r["reference_value"], r["measured_value"], 0.0) == "yes" else "differs"
        else:
            want = "pass" if _within(r["check"], r["measured_value"], r["reference_value"], r["bound"]) else "differs"
        assert r["status"] == want, r


def test_every_case_a_test_asserts_passes(rows):
    # a row whose test runs in the suite cannot be recorded as failing: its test would fail
    failing = [(r["case"], r["quantity"], r["measured_value"]) for r in rows
               if r["area"] != "paper case" and r["status"] != "pass"]
    assert not failing, failing


def test_table_holds_every_case_the_script_defines(rows, table_script):
    defined = {(c.area, c.case, c.quantity) for c in table_script.all_cases()}
    present = {(r["area"], r["case"], r["quantity"]) for r in rows if r["area"] != "paper case"}
    assert present == defined, {"not measured": sorted(defined - present), "no longer defined": sorted(present - defined)}
    assert {r["area"] for r in rows} <= set(table_script.AREAS)


def test_paper_cases_are_the_reproduction_table(rows):
    with open(ROOT / "docs" / "data" / "reproduction_table.csv", newline="") as fh:
        source = {r["case"]: r for r in csv.DictReader(fh) if r["model"] == "face value"}
    paper = [r for r in rows if r["area"] == "paper case"]
    assert len(paper) == len(source)
    for r in paper:
        name, nodes = re.fullmatch(r"(\S+) \((\d+) nodes\)", r["case"]).groups()
        s = source[name]
        assert int(nodes) == 10 * 4 ** int(s["mesh_level"]) + 2    # icosphere level L
        assert r["reference_value"] == s["paper_mode"]
        assert r["measured_value"] == (s["mode"] if s["status"] == "settled" else "")
        assert (r["status"] == "pass") == (s["agrees"] == "yes"), r
    # the page's agreement sentence counts what the reproduction report counts
    counts = load_example_module(PAPER / "report.py").agreement_counts(list(source.values()))["face value"]
    # (the AR 3 snapshot cases, set D, are not the paper's table and not in its count)
    judged = [r for r in paper if r["case"].endswith("(162 nodes)") and r["status"] != "not settled"
              and not r["case"].startswith("D_")]
    assert (sum(r["status"] == "pass" for r in judged), len(judged)) == counts
    assert f"{counts[0]} of the {counts[1]} settled cases" in PAGE.read_text()


@pytest.mark.parametrize("area", RECOMPUTED_AREAS)
def test_cheap_cases_measure_what_the_table_says(rows, table_script, area):
    # deterministic computations: a new measurement must land within the row's own tolerance
    # of the recorded one (relative and absolute rows), or within 0.05 of a recorded order
    # (a twentieth of the margin the order tests leave), and pass again
    recorded = {(r["area"], r["case"], r["quantity"]): r for r in rows}
    for case in table_script.all_cases():
        if case.area != area:
            continue
        row = recorded[(case.area, case.case, case.quantity)]
        new, old = float(case.measure()), float(row["measured_value"])
        if case.check == "rel":
            assert abs(new - old) <= case.bound * abs(case.reference_value), (case.case, new, old)
        elif case.check == "abs":
            assert abs(new - old) <= case.bound, (case.case, new, old)
        else:
            assert abs(new - old) <= 0.05, (case.case, new, old)
        assert _within(case.check, new, case.reference_value, case.bound), (case.case, new)
