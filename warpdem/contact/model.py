"""What a contact law declares, once, and what the rest of the code reads from it.

A law (warpdem/contact/linear.py, warpdem/contact/hertz_mindlin.py, registered in
warpdem/contact/registry.py) declares:
- its constants: one Warp struct built from ``material.*`` by ``build_params`` (which also
  checks the law's own keys, with one-line ConfigErrors, in ``check``);
- its per-pair history: named fields of ``width`` float64 values each, stored together as one
  opaque block per pair entry (``history_type``, a Warp vector of ``history_width`` float64).
  The neighbour store, migration, ghost creation, checkpoints and VTU frames move and copy
  that block by partner pid and never look inside it; only the law's functions read it;
- its Warp functions with the fixed signatures below, from which warpdem/contact/kernels.py
  builds the force, diagnostics and output kernels of that law:
  - ``pair(a, b, k, d, velocity_a, velocity_b, angular_velocity, radius, params, history)``
    -> PairResult: the force on b and both torques of the pair in entry k, updating its
    history (cleared when the pair opens); ``d`` is the branch vector from a's centre to b's
    (to b's periodic image in a periodic cell) and ``velocity_a``, ``velocity_b`` the centres'
    velocities (b's image's, with the cell's affine part; warpdem/contact/kernels.py);
  - ``forces(a, b, k, d, radius, params, history)`` -> ContactForces: the normal force and
    the stored tangential force of entry k from the branch vector (diagnostics, VTU);
  - ``wall(radius, overlap, params)`` -> wp.vec2d: (normal force [N], tangent stiffness
    dF/du [N/m]) of a sphere on a frictionless plane (walls and the servo's stiffness sum);
- its time step scale (``time_step``, multiplied by run.dt_factor), the typical wall
  stiffness that sets the fixed-point resolution of the wall stiffness sums, and the mean
  overlap a stress makes (``overlap_ratio``).
"""

import math
from collections.abc import Callable
from dataclasses import dataclass

import warp as wp

from warpdem.types import Real, Vec3


MEAN_FORCE_FACTOR = 4.0 * math.pi / ((1.0 - 0.4) * 4.0)
"""f / (p R^2) of the mean normal force f [N] of equal spheres of radius R under a mean
stress p [Pa], from the Love-Weber mean stress p = Z N f (2R) / (6V) with N / V = (1 - n) /
(4/3 pi R^3), at coordination Z = 4 and porosity n = 0.4: f = 4 pi p R^2 / ((1 - n) Z)."""


@dataclass(frozen=True)
class HistoryField:
    """One named part of a pair's history block."""

    name: str
    width: int
    """float64 values (1: a scalar, 3: a vector)."""
    carry: str
    """How the law carries it from step to step: 'tangent' (rotated into the new tangent
    plane, warpdem/contact/laws.py rotate_history), 'axial' (a scalar about the normal, kept),
    'normal' (the last contact normal; non-zero marks a touching pair)."""
    doc: str
    output: str | None = None
    """Name of the VTU cell array holding its magnitude per contact (None: not written)."""


@wp.struct
class PairResult:
    """Force on b (a gets the opposite) and the torques on a and b of one touching pair; its
    normal force [N] and overlap [m] (the periodic cell's stiffness sum, warpdem/cell.py)."""

    touching: int
    force: Vec3
    torque_a: Vec3
    torque_b: Vec3
    normal_force: Real
    overlap: Real


@wp.struct
class ContactForces:
    """Normal force [N] (0 when open) and stored tangential force [N] of one pair entry."""

    normal: Real
    tangential: Vec3


@dataclass(frozen=True)
class ContactLaw:
    """A declared contact law (see the module notes)."""

    name: str
    doc: str
    history: tuple[HistoryField, ...]
    history_type: type
    """Warp vector type of one pair's history block (length ``history_width``)."""
    params_type: type
    pair: object
    forces: object
    wall: object
    check: Callable
    """check(material): ConfigError naming the first bad key of this law."""
    build_params: Callable
    """build_params(material, dt) -> params_type instance."""
    time_step: Callable
    """time_step(material, r_min) -> the critical step scale [s] (times run.dt_factor)."""
    stiffness_scale: Callable
    """stiffness_scale(material, r_mean) -> a typical wall stiffness [N/m]."""
    overlap_ratio: Callable
    """overlap_ratio(material, stress) -> the mean overlap over the radius [-] of two equal
    spheres carrying the mean contact force under a mean stress [Pa] (MEAN_FORCE_FACTOR):
    the planned stress a material can carry is checked with it before a run."""
    mean_pair_stiffness: Callable | None = None
    """mean_pair_stiffness(material, r_mean) -> (k_n [N/m], k_s / k_n [-]) of two spheres of
    the mean radius, for Chang's model and E / Y (None: not a linear spring law)."""
    native_scatter: object = None
    """Optional: ``native_scatter(k0, k1, entry_row, partner_row, entry_image, owned_count,
    position, velocity, angular_velocity, radius, params, cell, history, force, torque,
    cell_sum, take_stiffness, sheared, row_stiffness, row_touching)``, a Warp function giving
    the same bits as the scatter kernel's walk over entries [k0, k1) with ``pair``, with walls
    and in a periodic cell (``sheared`` 1: a sheared one), where ``take_stiffness`` 1 also
    adds each owned row's stiffness terms and touching pairs, in the row's order, to
    ``row_stiffness`` and ``row_touching`` (warpdem/contact/kernels.py
    ``add_stiffness_rows``); faster, used on the CPU unless run.native = 'off'
    (warpdem/contact/spring_walk.py; None: the Warp walk)."""
    native_walls: object = None
    """Optional: ``native_walls(a0, a1, position, radius, params, wall_lo, wall_hi,
    force_resolution, stiffness_resolution, force, wall_sum)``, a Warp function giving the
    same bits as the scatter form's wall pass over the owned rows [a0, a1) with ``wall``;
    used on the CPU with walls (warpdem/contact/spring_walk.py; None: the Warp pass)."""

    def __post_init__(self) -> None:
        if self.history_type._length_ != self.history_width:
            raise ValueError(f"{self.name}: history_type holds {self.history_type._length_} "
                             f"values, the history fields {self.history_width}")

    @property
    def history_width(self) -> int:
        """float64 values per pair entry."""
        return sum(f.width for f in self.history)

    def layout(self) -> dict[str, slice]:
        """Columns of each history field in the block."""
        out, start = {}, 0
        for f in self.history:
            out[f.name] = slice(start, start + f.width)
            start += f.width
        return out
