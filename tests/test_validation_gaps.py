"""What ``warp-pcisph validate`` says and returns: every metric's value, tolerance and status; documented
gaps against an experiment reported as gaps (exit 0), a metric made worse than its documented figure
reported as a regression (exit 1), ``--strict`` failing on any miss. Synthetic cases: no simulation runs."""

from __future__ import annotations

import argparse
import json

import pytest

from warp_pcisph.validation import driver, gaps
from warp_pcisph.validation.cases import RunData
from warp_pcisph.validation.metrics import Metric

SURGE = "MAE Z/a vs a=1.125in, a/s=20"
DOCUMENTED = gaps.find_gap("surge_front", SURGE).documented


@pytest.fixture
def fake_case(monkeypatch):
    """The validation's registry replaced by one case with a passing metric and the surge-front MAE at a value
    the test sets (``holder["mae"]``)."""
    holder = {"mae": DOCUMENTED}

    def evaluate(runs, ctx):
        return [Metric("surge_front", "mean iterations", 3.0, 10.0),
                Metric("surge_front", SURGE, holder["mae"], 0.2, note="mean |Z/a - Z_ref/a|")], {}

    monkeypatch.setattr(driver, "RUNS", {"fake": lambda o: RunData("fake", 0.01, 1, 1.0)})
    monkeypatch.setattr(driver, "CASE_LIST", (driver.Case("fake", ("fake",), evaluate),))
    monkeypatch.setattr(driver, "CASES", ("fake",))
    return holder


def validate(tmp_path, strict=False):
    args = argparse.Namespace(cases=None, spacing=None, out_dir=str(tmp_path / "out"), quick=True, strict=strict)
    rc = driver.run_validation(args)
    return rc, json.loads((tmp_path / "out" / "report.json").read_text())


def test_a_documented_gap_exits_0_and_is_reported_as_a_gap(tmp_path, fake_case, capsys):
    rc, report = validate(tmp_path)
    out = capsys.readouterr().out
    assert rc == 0 and not report["passed"] and report["gaps"] == 1 and report["regressions"] == 0
    row = next(m for m in report["metrics"] if m["name"] == SURGE)
    assert row["status"] == "gap" and row["documented"] == DOCUMENTED and row["tol"] == 0.2
    assert f"| surge_front | {SURGE} (mean |Z/a - Z_ref/a|) | 0.2093 | <= 0.2 | gap (documented 0.2093) |" in out
    gap_line = next(line for line in out.splitlines() if line.startswith("- gap: surge_front"))
    assert "runs ahead of the experiment" in gap_line and gap_line.endswith(gaps.DOC)
    assert "no regression; 1 documented gap(s)" in out and "FAIL" not in out
    assert "gap (documented 0.2093)" in (tmp_path / "out" / "report.md").read_text()
    assert validate(tmp_path, strict=True)[0] == 1  # --strict: any miss fails


def test_a_metric_made_worse_than_documented_exits_1(tmp_path, fake_case, capsys):
    fake_case["mae"] = DOCUMENTED * (1 + gaps.MARGIN) * 1.01  # worse than the documented figure plus its margin
    rc, report = validate(tmp_path)
    out = capsys.readouterr().out
    assert rc == 1 and report["regressions"] == 1
    assert "**FAIL** (regression)" in out and "worse than the documented 0.2093 by more than 10%" in out
    fake_case["mae"] = 0.19  # back within the tolerance: a pass, also under --strict
    assert validate(tmp_path, strict=True)[0] == 0


def test_an_undocumented_miss_is_a_regression():
    m = Metric("hydrostatic", "pressure rel. L2 error", 0.5, 0.15)
    assert gaps.status(m) == ("FAIL", None) and gaps.exit_code([m]) == 1
    ok = Metric("hydrostatic", "pressure rel. L2 error", 0.05, 0.15)
    assert gaps.status(ok) == ("pass", None) and gaps.exit_code([ok], strict=True) == 0


def test_every_gap_reason_speaks_physics_and_links_the_docs():
    import re
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[1] / "docs" / "validation.md").read_text()
    assert "## Documented gaps" in doc
    for g in gaps.GAPS:
        assert not re.search(r"#\d|issue|commit|[0-9a-f]{7,}", g.reason), g
        assert g.prefix in doc.replace("\\|", "|"), g.prefix  # every figure is in the docs' table
