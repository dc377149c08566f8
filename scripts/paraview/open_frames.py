"""Open a run's VTU series in ParaView and draw the last frame (docs/paraview.md "Checked in
ParaView"): run by hand with ParaView's own Python, not by the tests or CI,

    xvfb-run -a pvbatch scripts/paraview/open_frames.py RUN/vtk picture.png

(``xvfb-run`` where there is no display; Debian: ``apt-get install paraview python3-paraview
xvfb``). Prints, for each series (cell or walls, particles, contacts), its frame count and the
last frame's points, cells, bounds and arrays as ParaView reads them; then draws the cell or
walls as a wireframe and the spheres as points coloured by their mean stress, seen along y
(the xz plane, where a simple shear tilts the cell).
"""

import sys
from pathlib import Path

from paraview.simple import (ColorBy, GetActiveViewOrCreate, OpenDataFile, Render,
                             SaveScreenshot, Show, UpdatePipeline)


def main(vtk: Path, picture: str) -> None:
    boundary = "cell" if (vtk / "cell.pvd").is_file() else "walls"
    readers = {}
    for name in (boundary, "particles", "contacts"):
        reader = OpenDataFile(str(vtk / f"{name}.pvd"))
        times = reader.TimestepValues
        UpdatePipeline(time=times[-1], proxy=reader)
        info = reader.GetDataInformation()
        points = [reader.PointData.GetArray(i).GetName() for i in range(len(reader.PointData))]
        cells = [reader.CellData.GetArray(i).GetName() for i in range(len(reader.CellData))]
        bounds = [round(b * 1e3, 3) for b in info.GetBounds()]
        print(f"{name}: {len(times)} frames; the last (t = {times[-1]:.4g} s): "
              f"{info.GetNumberOfPoints()} points, {info.GetNumberOfCells()} cells, bounds "
              f"{bounds} mm, point data {points}, cell data {cells}")
        readers[name] = reader
    view = GetActiveViewOrCreate("RenderView")
    view.ViewTime = readers["particles"].TimestepValues[-1]
    outline = Show(readers[boundary], view)
    outline.Representation = "Wireframe"
    outline.LineWidth = 2.0
    spheres = Show(readers["particles"], view)
    spheres.Representation = "Points"
    spheres.PointSize = 5.0
    ColorBy(spheres, ("POINTS", "mean_stress"))
    view.CameraPosition = [0.0, -1.0, 0.0]
    view.CameraFocalPoint = [0.0, 0.0, 0.0]
    view.CameraViewUp = [0.0, 0.0, 1.0]
    view.ResetCamera()
    Render(view)
    SaveScreenshot(picture, view, ImageResolution=[800, 600])
    print(f"drawn: {picture}")


if __name__ == "__main__":
    main(Path(sys.argv[1]), sys.argv[2])
