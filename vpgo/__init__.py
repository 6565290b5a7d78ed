"""The VP-GO action-conditioned stochastic video prediction model."""

from vpgo.model import CONFIGS, VPGO, VPGOConfig, count_parameters

__all__ = ["CONFIGS", "VPGO", "VPGOConfig", "count_parameters"]
