"""Editing: move joints to meet motion goals with the exact derivatives."""
