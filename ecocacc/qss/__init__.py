"""Backward quasistatic evaluator (thesis §7.1, after the ETH QSS Toolbox).

Blocks, one module each: :mod:`.vehicle`, :mod:`.transmission`, :mod:`.motor`,
:mod:`.auxiliary`, :mod:`.battery`; chained by :func:`evaluate`
(:mod:`.chain`). Parameters: :mod:`.params`. Controller power-model fit:
:mod:`.fit`. Measured-data validation: :mod:`.measured`.
"""

from .chain import ENERGY_TERMS, J_PER_KWH, EnergyResult, evaluate
from .params import QSSParams, qss_params_for

__all__ = ["evaluate", "EnergyResult", "ENERGY_TERMS", "J_PER_KWH", "QSSParams", "qss_params_for"]
