"""Figures of results (matplotlib only here; the numerics never import this package at module level)."""
