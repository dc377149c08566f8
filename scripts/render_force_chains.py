"""Render a picture of the force chains of one VTU frame (matplotlib, no display needed).

    python scripts/render_force_chains.py RUN_DIR/vtk [FRAME] [OUT.png]

Draws the contacts of a slab through the middle of the sample (|y - y_mid| < 1.5 mean
diameters) as lines whose width and colour follow the normal force, over the particles of the
slab coloured by their displacement since the start of shear. Reads the files with VTK's readers.
"""

import sys
from pathlib import Path

import numpy as np


def main(argv: list[str]) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from vtk.util.numpy_support import vtk_to_numpy

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from vtk_helpers import load, read_pvd

    vtk_dir = Path(argv[0])
    frames = read_pvd(vtk_dir / "particles.pvd")
    index = int(argv[1]) % len(frames) if len(argv) > 1 else len(frames) - 1
    out = Path(argv[2]) if len(argv) > 2 else Path("force_chains.png")
    particles = load(frames[index][1])
    contacts = load(read_pvd(vtk_dir / "contacts.pvd")[index][1])
    x = vtk_to_numpy(particles.GetPoints().GetData())
    r = vtk_to_numpy(particles.GetPointData().GetArray("radius"))
    disp = np.linalg.norm(vtk_to_numpy(particles.GetPointData().GetArray("displacement")), axis=1)
    points = vtk_to_numpy(contacts.GetPoints().GetData())
    lines = len(points) // 2
    a, b = points[:lines], points[lines:]
    fn = vtk_to_numpy(contacts.GetCellData().GetArray("normal_force"))
    y_mid = 0.5 * (x[:, 1].min() + x[:, 1].max())
    half = 3.0 * r.mean()
    in_slab = np.abs(x[:, 1] - y_mid) < half
    chain = (np.abs(a[:, 1] - y_mid) < half) & (np.abs(b[:, 1] - y_mid) < half)
    fig, ax = plt.subplots(figsize=(6, 7))
    for xi, ri, di in zip(x[in_slab], r[in_slab], disp[in_slab]):
        ax.add_patch(plt.Circle((xi[0] * 1e3, xi[2] * 1e3), ri * 1e3,
                                color=plt.cm.Greys(0.15 + 0.5 * di / max(disp.max(), 1e-30)),
                                lw=0))
    segments = np.stack([a[chain][:, [0, 2]], b[chain][:, [0, 2]]], axis=1) * 1e3
    scale = np.minimum(fn[chain] / fn.mean(), 3.0)
    collection = LineCollection(segments, linewidths=0.3 + 1.2 * scale, cmap="inferno_r",
                                array=fn[chain])
    ax.add_collection(collection)
    fig.colorbar(collection, ax=ax, label="normal force [N]", shrink=0.7)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("z (axial) [mm]")
    ax.set_title(f"force chains, frame {index}, t = {frames[index][0]:.3g} s")
    fig.tight_layout()
    fig.savefig(out, dpi=130)
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
