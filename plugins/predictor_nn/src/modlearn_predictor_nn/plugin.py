"""Entry point of the ``predictor_nn`` plugin: registers predictor ``nn`` (torch is imported only
when a predictor is built)."""

from modlearn import hookimpl


@hookimpl
def modlearn_register_components(registry):
    from modlearn_predictor_nn.predictor import NeuralPredictor

    registry.add(NeuralPredictor)
