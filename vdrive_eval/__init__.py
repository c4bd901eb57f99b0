"""vdrive-eval: planner evaluation whose every number names the convention that made it."""

__version__ = "0.1.0"
