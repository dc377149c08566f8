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


def _cpu_compiler_flags() -> str:
    """Warp's CPU flags (``wp.config.cpu_compiler_flags``; None means host features, LLVM
    defaults) plus ``-fno-slp-vectorize``. LLVM's SLP vectoriser packs pairs of the scalar
    float64 operations of a kernel body into 2-wide ones; on this project's kernels the
    shuffles cost more than they save: without it the leapfrog took 202 against 406 us and
    the contact kernel 1,579 against 1,634 us per step of the 10,000-sphere bench
    (docs/performance.md). It changes no result: the same IEEE operations either way."""
    flags = wp.config.cpu_compiler_flags
    return ("-march=native" if flags is None else flags) + " -fno-slp-vectorize"


MODULE_OPTIONS = {"cpu_compiler_flags": _cpu_compiler_flags()}
"""Warp module options of every kernel module of the package (``wp.set_module_options`` for
shared modules, ``module_options`` for the per-law ones)."""
