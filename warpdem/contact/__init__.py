"""Sphere-sphere and sphere-wall contact physics."""
