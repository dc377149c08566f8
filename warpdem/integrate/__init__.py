"""Time integration: leapfrog with YADE's global damping."""
