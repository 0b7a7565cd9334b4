"""Checks: 3D interference of the fabricated parts over the cycle."""
