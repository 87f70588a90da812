"""Entry point of the ``predictor_counts`` plugin: registers predictor ``counts``."""

from modlearn import hookimpl


@hookimpl
def modlearn_register_components(registry):
    from modlearn_predictor_counts.predictor import CountsPredictor

    registry.add(CountsPredictor)
