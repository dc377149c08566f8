"""VTU series read back with VTK's XML readers (one rank; tests/test_mpi_suite.py does 2)."""

import subprocess
import sys

from vtk_helpers import check_series


def test_vtu_series_loads_in_vtk(tmp_path):
    """Load every frame of the .pvd series with the documented arrays and force-chain lines."""
    result = subprocess.run(
        [sys.executable, "-m", "warpdem", "triax", "--preset", "tiny", "--output-dir",
         str(tmp_path), "--set", "output.vtk_interval=3000", "--set", "test.axial_strain=0.02"],
        capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert check_series(tmp_path / "vtk", 300) >= 4


def test_frames_off_by_default(tmp_path):
    """Write no vtk folder when output.vtk_interval = 0."""
    result = subprocess.run(
        [sys.executable, "-m", "warpdem", "triax", "--preset", "tiny", "--output-dir",
         str(tmp_path), "--set", "test.axial_strain=0.005"],
        capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert not (tmp_path / "vtk").exists()
