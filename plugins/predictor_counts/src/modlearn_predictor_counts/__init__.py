"""modlearn predictor ``counts``: the count forward model of paper section 3.1 (eq. 1, 2)."""

from modlearn_predictor_counts.predictor import FORMAT_NAME, FORMAT_VERSION, CountsPredictor

__all__ = ["CountsPredictor", "FORMAT_VERSION", "FORMAT_NAME"]
