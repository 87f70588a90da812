"""modlearn predictor ``nn``: a factored neural forward model (torch), the count model's contract."""

from modlearn_predictor_nn.predictor import FORMAT_NAME, FORMAT_VERSION, NeuralPredictor

__all__ = ["NeuralPredictor", "FORMAT_NAME", "FORMAT_VERSION"]
