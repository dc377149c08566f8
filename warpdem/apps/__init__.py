"""Applications built on the DEM step."""
