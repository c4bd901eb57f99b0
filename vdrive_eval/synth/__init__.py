"""Deterministic nuScenes-format synthetic scenes for tests and the embedded default data."""
