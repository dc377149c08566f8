"""ParaView output: VTU pieces per rank, PVTU per frame, PVD time series (meshio for the pieces).

Layout under ``DIR/vtk/``:
- ``particles_FFFFF_RRRR.vtu``: owned particles of rank RRRR as vertex points with point data
  radius, pid, rank, velocity, angular_velocity, force, torque, coordination_number,
  displacement (since the start of shear), stress (the sphere's Love-Weber stress [Pa], 9
  components, compression positive), mean_stress [Pa] (its trace / 3) and rattler (1 for a
  rattler: docs/triaxial.md "Fabric and networks") and non_affine_motion (D2_min since the
  start of shear over the mean radius squared, NaN before it), so a shear band and the
  force-bearing skeleton show in ParaView;
- ``contacts_FFFFF_RRRR.vtu``: the touching pairs whose lower-pid sphere this rank owns, as line
  cells between the two centres, with cell data pid_a, pid_b, normal_force, shear_force [N]
  and the contact law's history outputs (both laws: rolling_moment [N m]) (force chains);
- ``walls_FFFFF.vtu`` (rank 0): the six walls as quads with cell data wall (0..5) and
  normal_stress [Pa]; in a periodic cell ``cell_FFFFF.vtu``, the cell's six faces (its
  deforming box) with the cell stress's normal components, and ``cell.pvd``; particles are
  drawn inside the cell and a contact across a face as a line to the partner's image;
- ``particles_FFFFF.pvtu``, ``contacts_FFFFF.pvtu``: the pieces of one frame;
- ``particles.pvd``, ``contacts.pvd``, ``walls.pvd``: every frame with its simulation time.
Open ``particles.pvd`` (and the two others) in ParaView 5.11+.
"""

from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
from mpi4py import MPI

from warpdem.io.outdir import atomic_path


VTK_TYPES = {np.dtype(np.float64): "Float64", np.dtype(np.int64): "Int64",
             np.dtype(np.int32): "Int32"}


def _pvtu(path: Path, pieces: list[str], point_data: dict, cell_data: dict) -> None:
    def arrays(data):
        return "".join(
            f'<PDataArray type="{VTK_TYPES[np.dtype(dtype)]}" Name={quoteattr(name)}'
            + (f' NumberOfComponents="{n}"' if n > 1 else "") + "/>\n"
            for name, (dtype, n) in data.items())

    text = ('<?xml version="1.0"?>\n<VTKFile type="PUnstructuredGrid" version="0.1" '
            'byte_order="LittleEndian">\n<PUnstructuredGrid GhostLevel="0">\n'
            '<PPoints><PDataArray type="Float64" NumberOfComponents="3"/></PPoints>\n'
            f"<PPointData>\n{arrays(point_data)}</PPointData>\n"
            f"<PCellData>\n{arrays(cell_data)}</PCellData>\n"
            + "".join(f"<Piece Source={quoteattr(p)}/>\n" for p in pieces)
            + "</PUnstructuredGrid>\n</VTKFile>\n")
    path.write_text(text)


def _pvd(path: Path, frames: list[tuple[float, str]]) -> None:
    rows = "".join(f'<DataSet timestep="{t!r}" part="0" file={quoteattr(f)}/>\n'
                   for t, f in frames)
    with atomic_path(path) as tmp:
        tmp.write_text('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n'
                       f"<Collection>\n{rows}</Collection>\n</VTKFile>\n")


def _schema(data: dict) -> dict:
    return {k: (v.dtype, 1 if v.ndim == 1 else v.shape[1]) for k, v in data.items()}


def contact_network(sim) -> dict:
    """Touching pairs whose lower-pid sphere is owned here: endpoints, the normal and
    tangential force magnitudes (the law's ``forces``, warpdem/contact/model.py) and the
    magnitude of every history field the law marks for output."""
    from warpdem.diagnostics import touching_pairs

    p = sim.particles
    nl = sim.neighbor
    x = p.host("position")
    pid = p.host("pid")
    pairs = touching_pairs(sim)
    a, b = pairs["row"], pairs["partner"]
    start, end = sim.boundary.contact_segment(x[a], x[b], pairs["branch"])
    out = {"a": start, "b": end, "pid_a": pid[a], "pid_b": pid[b],
           "normal_force": pairs["normal_force"], "shear_force": pairs["shear_force"]}
    block = nl.current.history.numpy()[pairs["entry"]]
    for field in sim.law.history:
        if field.output:
            out[field.output] = np.linalg.norm(block[:, nl.layout[field.name]], axis=1)
    return out


class VtuWriter:
    """Writes frames collectively; rank 0 keeps the index files.

    Args:
        directory: the run's output directory (frames go to ``directory/vtk``).
        comm: communicator of the run.
    """

    def __init__(self, directory: Path, comm: MPI.Comm):
        self.directory = Path(directory) / "vtk"
        self.comm = comm
        self.frames: list[tuple[float, int]] = []
        if comm.rank == 0:
            self.directory.mkdir(parents=True, exist_ok=True)
        comm.Barrier()

    def write(self, sim, stresses: np.ndarray, reference_lengths=None) -> None:
        """Write one frame of the current state (collective); ``reference_lengths``: the box at
        the shear's start [m] (D2_min's reference; None before the shear)."""
        import meshio

        frame = len(self.frames)
        rank = self.comm.rank
        owned = sim.particles.owned_count
        x = sim.boundary.wrapped(sim.owned("position").copy())
        point_data = {
            "radius": sim.owned("radius").copy(), "pid": sim.owned("pid").copy(),
            "rank": np.full(owned, rank, dtype=np.int32),
            "velocity": sim.owned("velocity").copy(),
            "angular_velocity": sim.owned("angular_velocity").copy(),
            "force": sim.owned("force").copy(), "torque": sim.owned("torque").copy(),
            "coordination_number": sim.owned("contact_number").astype(np.int32),
            "displacement": sim.owned("position") - sim.owned("position_start"),
        } | _sphere_network(sim, reference_lengths)
        net = contact_network(sim)
        lines = len(net["pid_a"])
        cell_data = {k: v for k, v in net.items() if k not in ("a", "b")}  # the line ends
        has = self.comm.allgather((owned > 0, lines > 0))
        if owned:
            meshio.write(self.directory / f"particles_{frame:05d}_{rank:04d}.vtu",
                         meshio.Mesh(x, [("vertex", np.arange(owned).reshape(-1, 1))],
                                     point_data=point_data), binary=True, compression=None)
        if lines:
            points = np.vstack([net["a"], net["b"]])
            cells = np.column_stack([np.arange(lines), lines + np.arange(lines)])
            meshio.write(self.directory / f"contacts_{frame:05d}_{rank:04d}.vtu",
                         meshio.Mesh(points, [("line", cells)],
                                     cell_data={k: [v] for k, v in cell_data.items()}),
                         binary=True, compression=None)
        if rank == 0:
            self._write_walls(frame, sim, stresses)
            ranks = range(self.comm.size)
            _pvtu(self.directory / f"particles_{frame:05d}.pvtu",
                  [f"particles_{frame:05d}_{q:04d}.vtu" for q in ranks if has[q][0]],
                  _schema(point_data), {})
            _pvtu(self.directory / f"contacts_{frame:05d}.pvtu",
                  [f"contacts_{frame:05d}_{q:04d}.vtu" for q in ranks if has[q][1]],
                  {}, _schema(cell_data))
            self.frames.append((sim.time, frame))
            for name in ("particles", "contacts"):
                _pvd(self.directory / f"{name}.pvd",
                     [(t, f"{name}_{f:05d}.pvtu") for t, f in self.frames])
            box = sim.boundary.frame_name
            _pvd(self.directory / f"{box}.pvd",
                 [(t, f"{box}_{f:05d}.vtu") for t, f in self.frames])
        else:
            self.frames.append((sim.time, frame))
        self.comm.Barrier()

    def _write_walls(self, frame: int, sim, stresses: np.ndarray) -> None:
        import meshio

        corners = sim.boundary.corners()
        quads = np.array([[0, 2, 6, 4], [1, 3, 7, 5], [0, 1, 5, 4], [2, 3, 7, 6],
                          [0, 1, 3, 2], [4, 5, 7, 6]])
        box = sim.boundary.frame_name
        meshio.write(self.directory / f"{box}_{frame:05d}.vtu",
                     meshio.Mesh(corners, [("quad", quads)],
                                 cell_data={"wall": [np.arange(6, dtype=np.int32)],
                                            "normal_stress": [np.asarray(stresses, float)]}),
                     binary=True, compression=None)


def _sphere_network(sim, reference_lengths) -> dict:
    """Per owned sphere its Love-Weber stress (9 components) and mean stress [Pa], its rattler
    flag and its D2_min since the shear's start (collective: the network is gathered,
    warpdem/diagnostics.py)."""
    from warpdem.diagnostics import gathered_contacts, non_affine_motion, sphere_stresses
    from warpdem.fabric import rattlers

    contacts = gathered_contacts(sim)
    stress = sphere_stresses(sim, contacts)
    rattler = rattlers(contacts["pid_a"], contacts["pid_b"], sim.global_count())
    return {"stress": stress.reshape(len(stress), 9),
            "mean_stress": np.trace(stress, axis1=1, axis2=2) / 3.0,
            "rattler": rattler[sim.owned("pid")].astype(np.int32),
            "non_affine_motion": non_affine_motion(sim, contacts, reference_lengths)}
