"""The validation report's command runs end to end on the tiny configuration."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration  # whole runs: left out by run_tests.sh --fast

ROOT = Path(__file__).resolve().parents[1]


def test_validation_report_runs_on_tiny(tmp_path):
    """Run every study, the Table 1 tests and the calibration; write tables and figures."""
    report = tmp_path / "validation.md"
    result = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "validation_report.py"), "--preset", "tiny",
         "--set", "test.axial_strain=0.03", "--output-dir", str(tmp_path / "runs"),
         "--report", str(report)], capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    text = report.read_text()
    for heading in ("figure9 friction", "figure11 rolling", "table1 compression",
                    "table1 extension", "Calibration against the experiment"):
        assert heading in text
    figures = list((tmp_path / "validation_figures").glob("*.png"))
    assert len(figures) >= 8
    results = json.loads((tmp_path / "runs" / "results.json").read_text())
    assert results["calibration"]["tests"] >= 1
    # --report-only rebuilds the same page from the finished tests without running any
    again = tmp_path / "rebuilt.md"
    result = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "validation_report.py"), "--preset", "tiny",
         "--set", "test.axial_strain=0.03", "--output-dir", str(tmp_path / "runs"),
         "--report", str(again), "--report-only"], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert again.read_text().replace("rebuilt", "validation") == text
