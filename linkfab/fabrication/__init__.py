"""Fabrication: hardware, build123d parts, meshes and the exported files."""
