"""Checks of a written VTU series with VTK's own XML readers (used by tests/ and mpi/)."""

import xml.etree.ElementTree as ElementTree
from pathlib import Path

import numpy as np

PARTICLE_ARRAYS = {"radius": 1, "pid": 1, "rank": 1, "velocity": 3, "angular_velocity": 3,
                   "force": 3, "torque": 3, "coordination_number": 1, "displacement": 3,
                   "stress": 9, "mean_stress": 1, "rattler": 1, "non_affine_motion": 1}
CONTACT_ARRAYS = ["pid_a", "pid_b", "normal_force", "shear_force", "rolling_moment"]


def read_pvd(path: Path) -> list[tuple[float, Path]]:
    root = ElementTree.parse(path).getroot()
    return [(float(d.get("timestep")), path.parent / d.get("file"))
            for d in root.iter("DataSet")]


def load(path: Path):
    import vtk

    reader = (vtk.vtkXMLPUnstructuredGridReader() if path.suffix == ".pvtu"
              else vtk.vtkXMLUnstructuredGridReader())
    reader.SetFileName(str(path))
    reader.Update()
    return reader.GetOutput()


def check_series(vtk_dir: Path, particles: int) -> int:
    """Assert the documented structure of every frame; returns the number of frames."""
    from vtk.util.numpy_support import vtk_to_numpy

    frames = read_pvd(vtk_dir / "particles.pvd")
    contacts = read_pvd(vtk_dir / "contacts.pvd")
    walls = read_pvd(vtk_dir / "walls.pvd")
    assert len(frames) >= 2 and len(frames) == len(contacts) == len(walls)
    times = [t for t, _ in frames]
    assert all(b > a for a, b in zip(times, times[1:])), "frame times not increasing"
    for (_, pfile), (_, cfile), (_, wfile) in zip(frames, contacts, walls):
        grid = load(pfile)
        assert grid.GetNumberOfPoints() == particles
        data = grid.GetPointData()
        for name, components in PARTICLE_ARRAYS.items():
            array = data.GetArray(name)
            assert array is not None, f"{pfile.name}: no {name}"
            assert array.GetNumberOfTuples() == particles
            assert array.GetNumberOfComponents() == components
        points = vtk_to_numpy(grid.GetPoints().GetData())
        pid = vtk_to_numpy(data.GetArray("pid"))
        assert np.array_equal(np.sort(pid), np.arange(particles))
        where = dict(zip(pid.tolist(), points))
        net = load(cfile)
        lines = net.GetNumberOfCells()
        assert lines > 0
        cell = net.GetCellData()
        for name in CONTACT_ARRAYS:
            assert cell.GetArray(name).GetNumberOfTuples() == lines
        pid_a = vtk_to_numpy(cell.GetArray("pid_a"))
        pid_b = vtk_to_numpy(cell.GetArray("pid_b"))
        assert np.all(pid_a < pid_b)
        assert np.all(vtk_to_numpy(cell.GetArray("normal_force")) > 0)
        for c in range(lines):
            ids = net.GetCell(c).GetPointIds()
            ends = [np.array(net.GetPoint(ids.GetId(k))) for k in range(2)]
            assert np.array_equal(ends[0], where[int(pid_a[c])])
            assert np.array_equal(ends[1], where[int(pid_b[c])])
        box = load(wfile)
        assert box.GetNumberOfCells() == 6
        assert box.GetCellData().GetArray("normal_stress").GetNumberOfTuples() == 6
    return len(frames)
