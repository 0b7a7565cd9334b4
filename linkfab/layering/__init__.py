"""Layering: collision-free stacks of the parts over the continuous motion."""
