"""Numeric precision of the whole package, chosen here only.

Positions must be float64 (docs/design.md: in float32 a slow sphere does not move at all), so
float64 is used throughout: ``Real`` for scalars, ``Vec3`` for vectors, ``np_real`` on the host.
"""

import numpy as np
import warp as wp

Real = wp.float64
"""Warp scalar type of every physical quantity."""

Vec3 = wp.vec3d
"""Warp 3-vector of ``Real``."""

np_real = np.float64
"""Host dtype matching ``Real``."""

DTYPE_NAME = "float64"
"""Name reported by ``bench`` and written to results."""
