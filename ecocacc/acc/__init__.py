"""Baseline controllers: fixed-gap, time-gap (Milanés & Shladover ACC), IDM, CACC (Ploeg), SUMO's models."""

from .fixed_gap import FixedGapACC, FixedGapSpec

__all__ = ["FixedGapACC", "FixedGapSpec"]
