"""The six frictionless, axis-aligned walls of the box and their servo control."""
