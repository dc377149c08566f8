"""The recorded time series of a test."""

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from warpdem.phases import SHEAR
from warpdem.walls.servo import SHEAR_EDGE


@dataclass
class Recorder:
    """Time series kept on every rank (identical everywhere), written by rank 0."""

    rows: dict = field(default_factory=dict)

    DERIVED: ClassVar[tuple] = ("axial_strain", "volumetric_strain", "strain_xx", "strain_yy",
                                "strain_zz", "shear_strain")
    """Series computed from the walls by ``series`` (not stored)."""

    def add(self, **values) -> None:
        """Append a row; a key the earlier rows lack (a run resumed from a checkpoint of an
        earlier version) gets NaN on them."""
        before = len(self.rows.get("step", []))
        for key, value in values.items():
            self.rows.setdefault(key, [np.full_like(np.asarray(value, dtype=float), np.nan)
                                       ] * before).append(value)

    @classmethod
    def from_series(cls, series: dict) -> "Recorder":
        """A recorder continuing ``series`` (as ``series()`` gave it; a restart)."""
        return cls({k: list(v) for k, v in series.items() if k not in cls.DERIVED})

    def series(self) -> dict:
        """Arrays of every series, plus the true strains from the wall positions (zero at the
        start of shear, or at the first row before it) and, in a sheared cell, the shear
        strains (n, 3: xy, xz, yz)."""
        out = {k: np.asarray(v) for k, v in self.rows.items()}
        if "wall_lower" in out and len(out["step"]):
            length = out["wall_upper"] - out["wall_lower"]
            phase = out["phase"]
            start = np.nonzero(phase == SHEAR)[0]
            ref = length[start[0]] if len(start) else length[0]
            strain = np.log(ref / length)
            out["axial_strain"] = strain[:, 2]
            out["volumetric_strain"] = strain.sum(axis=1)
            out["strain_xx"], out["strain_yy"], out["strain_zz"] = strain.T
            if "cell_tilt" in out:
                # a sheared cell: gamma = tilt / L of the edge each tilt leans over
                out["shear_strain"] = out["cell_tilt"] / length[:, list(SHEAR_EDGE)]
        return out
