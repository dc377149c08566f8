"""What the study scripts share (scripts/liquefaction_study.py, scripts/critical_state_study.py):
one ``warpdem sweep`` per sample, resumable, its tests reanalysed with this version, and the
tables written to docs/runs/."""

import argparse
import csv
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "docs" / "runs"
"""Where a study's tables and figures are committed."""


def arguments(description: str, default_out: str) -> argparse.Namespace:
    """--out (the studies' run folder, outside the repository's tracked files) and --ranks."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--out", default=str(ROOT / "runs" / default_out))
    parser.add_argument("--ranks", type=int, default=1)
    return parser.parse_args()


def sweep_and_analyze(settings: list[str], directory: Path, ranks: int,
                      pattern: str) -> list[Path]:
    """Run ``warpdem sweep`` with ``settings`` into ``directory`` on ``ranks`` ranks (tests
    whose summary.json exists are skipped), recompute every test's summary from its recorded
    series with this version's analysis (``warpdem analyze``), and return the test folders
    matching ``pattern``, sorted."""
    command = [sys.executable, "-m", "warpdem", "sweep", *settings, "--output-dir",
               str(directory)]
    if ranks > 1:
        command = [str(Path(sys.executable).with_name("mpirun")), "-n", str(ranks), *command]
    print(" ".join(command), flush=True)
    subprocess.run(command, check=True, cwd=ROOT)
    tests = sorted(directory.glob(pattern))
    for test in tests:
        subprocess.run([sys.executable, "-m", "warpdem", "analyze", str(test)], check=True,
                       cwd=ROOT, stdout=subprocess.DEVNULL)
    return tests


def write_table(name: str, rows: list[dict]) -> None:
    """docs/runs/NAME as CSV, the first row's keys as the header."""
    with open(RUNS / name, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print(f"wrote docs/runs/{name}")
