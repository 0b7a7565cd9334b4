"""Presentation: text, JSON and figures of the results."""
