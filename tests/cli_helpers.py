"""Running the CLI in a subprocess and reading what it left: shared by the CLI test files."""

import subprocess
import sys
from pathlib import Path

MPIEXEC = str(Path(sys.executable).with_name("mpiexec"))


def run_cli(*args, timeout=600, cwd=None, ranks: int = 0, **popen):
    """``python -m warpdem ARGS`` (under ``mpiexec -n ranks`` when ``ranks``), its output kept."""
    launcher = [MPIEXEC, "-n", str(ranks)] if ranks else []
    return subprocess.run([*launcher, sys.executable, "-m", "warpdem", *args],
                          capture_output=True, text=True, timeout=timeout, cwd=cwd, **popen)


def one_error_line(result, fragment: str, code: int = 2) -> str:
    """The single stderr line of a refusal (exit ``code``), checked to contain ``fragment``."""
    assert result.returncode == code, result.stderr[-2000:]
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert fragment in lines[0] and "Traceback" not in result.stderr, result.stderr
    return lines[0]


def snapshot(directory: Path) -> dict:
    """Every file under ``directory`` with its size and modification time."""
    return {str(p.relative_to(directory)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(directory.rglob("*")) if p.is_file()}
