"""The paper's experiments A2-A5: ``python -m scripts.experiments.NAME``."""
