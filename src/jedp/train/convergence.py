"""Moved to :mod:`jedp.runs.convergence` (kept importable here for older callers)."""

from jedp.runs.convergence import Convergence, detect_convergence, smooth

__all__ = ["Convergence", "detect_convergence", "smooth"]
