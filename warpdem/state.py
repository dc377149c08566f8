"""Per-rank particle state: struct-of-arrays Warp arrays, owned rows first, then ghost rows.

Rows ``[0, owned_count)`` belong to this rank; rows ``[owned_count, owned_count + ghost_count)``
are copies of particles owned by other ranks (halo). ``capacity`` rows are allocated and grown
by 1.5x when needed, so a step never allocates. Every row has a global ``pid`` (int64): it keys
contact history, orders every per-particle sum and output, and is the test oracle.
"""

import enum
from dataclasses import dataclass

import numpy as np
import warp as wp

from warpdem.types import Real, Vec3


class Role(enum.IntFlag):
    """How a field travels between ranks."""

    NONE = 0
    BORDER = 1
    """Sent when a ghost is created (at a neighbour-list rebuild)."""
    FORWARD = 2
    """Refreshed on ghosts every step."""
    EXCHANGE = 4
    """Moves with a particle that changes owner."""


@dataclass(frozen=True)
class Field:
    dtype: type
    doc: str
    role: Role


PARTICLE_FIELDS: dict[str, Field] = {
    "pid": Field(wp.int64, "Global particle id [-]", Role.BORDER | Role.EXCHANGE),
    "position": Field(Vec3, "Centre [m]", Role.BORDER | Role.FORWARD | Role.EXCHANGE),
    "velocity": Field(Vec3, "Velocity at the half step [m/s]",
                      Role.BORDER | Role.FORWARD | Role.EXCHANGE),
    "angular_velocity": Field(
        Vec3, "Angular velocity at the half step [rad/s]",
        Role.BORDER | Role.FORWARD | Role.EXCHANGE
    ),
    "radius": Field(Real, "Radius [m]", Role.BORDER | Role.EXCHANGE),
    "image": Field(wp.vec3i, "Periodic image k: the row lies at position + k L [-] "
                   "(warpdem/cell.py; zero with walls)", Role.BORDER),
    "self_row": Field(wp.int32, "For a ghost that is a periodic image of a sphere this rank "
                      "owns: that sphere's row; else -1 (warpdem/cell.py)", Role.NONE),
    "mass": Field(Real, "Mass [kg]", Role.EXCHANGE),
    "inertia": Field(Real, "Moment of inertia 2/5 m R^2 [kg m^2]", Role.EXCHANGE),
    "position_ref": Field(Vec3, "Centre at the last neighbour-list build [m]", Role.EXCHANGE),
    "position_start": Field(Vec3, "Centre at the start of shear [m]", Role.EXCHANGE),
    "force": Field(Vec3, "Total force of the last step [N] (valid on owned rows)", Role.NONE),
    "torque": Field(Vec3, "Total torque of the last step [N m] (valid on owned rows)", Role.NONE),
    "contact_force_sum": Field(Real, "Sum of |contact force| over sphere contacts [N]", Role.NONE),
    "contact_number": Field(wp.int32, "Number of touching sphere partners [-]", Role.NONE),
}
"""Every per-particle field with its dtype, meaning and travel role; halo and migration pack
from this table only."""


def grow_capacity(needed: int, current: int) -> int:
    """Capacity after growth: at least ``needed``, at least 1.5x ``current``."""
    return max(needed, int(current * 1.5) + 1)


class Particles:
    """Struct-of-arrays particle storage of one rank.

    Args:
        capacity: rows to allocate (owned plus ghosts).
        device: Warp device name.
    """

    def __init__(self, capacity: int, device: str):
        self.device = device
        self._on_cpu = wp.get_device(device).is_cpu
        self.capacity = 0
        self.owned_count = 0
        self.ghost_count = 0
        self.arrays: dict[str, wp.array] = {}
        self.version = 0
        """Bumped whenever the arrays are reallocated."""
        self.reserve(max(capacity, 1))

    @property
    def total_count(self) -> int:
        """Owned plus ghost rows in use."""
        return self.owned_count + self.ghost_count

    def __getattr__(self, name: str) -> wp.array:
        arrays = self.__dict__.get("arrays")
        if arrays is not None and name in arrays:
            return arrays[name]
        raise AttributeError(name)

    def reserve(self, capacity: int) -> bool:
        """Grow to at least ``capacity`` rows keeping the rows in use; True if reallocated."""
        if capacity <= self.capacity:
            return False
        new_capacity = grow_capacity(capacity, self.capacity)
        used = self.total_count
        for name, field in PARTICLE_FIELDS.items():
            array = wp.zeros(new_capacity, dtype=field.dtype, device=self.device)
            old = self.arrays.get(name)
            if old is not None and used:
                wp.copy(array, old, count=used)
            self.arrays[name] = array
        self.capacity = new_capacity
        self.version += 1
        return True

    def host(self, name: str, rows: slice | None = None) -> np.ndarray:
        """Host copy (a view on the CPU device) of a field's rows in use."""
        view = self.arrays[name].numpy()
        return view[rows if rows is not None else slice(0, self.total_count)]

    def set_rows(self, name: str, values: np.ndarray, start: int = 0) -> None:
        """Write host values into rows ``[start, start + len(values))`` of a field."""
        count = len(values)
        if count == 0:
            return
        if self._on_cpu:
            # numpy() is a view on the CPU: write it (a rebuild makes dozens of these calls)
            self.arrays[name].numpy()[start:start + count] = values
            return
        dtype = PARTICLE_FIELDS[name].dtype
        src = wp.array(np.ascontiguousarray(values), dtype=dtype, device=self.device)
        wp.copy(self.arrays[name], src, dest_offset=start, count=count)
