"""The VP-GO action-conditioned stochastic video prediction model."""
