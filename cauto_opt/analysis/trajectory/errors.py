"""Errors of trajectory planning."""

from __future__ import annotations

from cauto_opt.errors import CautoOptError

__all__ = ["PlanningError"]


class PlanningError(CautoOptError):
    """A trajectory could not be planned (message says which part)."""
