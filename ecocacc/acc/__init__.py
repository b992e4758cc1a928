"""Baseline controllers."""

from .fixed_gap import FixedGapACC, FixedGapSpec

__all__ = ["FixedGapACC", "FixedGapSpec"]
