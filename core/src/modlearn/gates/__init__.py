"""The core's built-in gates, registered through the same entry point (``core_gates``) and hook
as any plugin's components, from the list :data:`BUILTIN_GATES`. One module per gate:

* ``paper``       (:mod:`.paper`)  -- the paper's gate as written: section 3.3's
  g_i = prod_t exp(lambda p_i^t) over the last T transitions, section 3.4's "all g_i small".
* ``fit``         (:mod:`.fit`)    -- section 3.3's selection (optionally over changes of state);
  a module is added when the trial's evidence shows every module wrong (:mod:`.evidence`).
* ``bayes``       (:mod:`.bayes`)  -- a Bayesian mode filter with an explicit "new module" hypothesis.
* ``rlcd``        (:mod:`.rlcd`)   -- RL-CD's model-quality trace (Silva et al., ICML 2006).
* ``oracle``, ``oracle_step`` (:mod:`.oracle`) -- the module chosen by the true opponent policy
  (upper-bound baselines).

:mod:`.evidence` holds the trial-fit evidence that ``fit`` and ``bayes`` share; :mod:`.state`
the checked readers of a gate's checkpoint.
"""

from __future__ import annotations

from typing import Any

from modlearn.gates.bayes import BayesGate, BayesGateConfig, module_likelihood
from modlearn.gates.evidence import FitConfig, TrialFit
from modlearn.gates.fit import FitGate, FitGateConfig
from modlearn.gates.oracle import OracleGate, OracleStepGate
from modlearn.gates.paper import PaperGate, PaperGateConfig
from modlearn.gates.rlcd import RLCDGate, RLCDGateConfig
from modlearn.hookspecs import hookimpl

__all__ = [
    "BUILTIN_GATES",
    "BayesGate",
    "BayesGateConfig",
    "FitConfig",
    "FitGate",
    "FitGateConfig",
    "OracleGate",
    "OracleStepGate",
    "PaperGate",
    "PaperGateConfig",
    "RLCDGate",
    "RLCDGateConfig",
    "TrialFit",
    "module_likelihood",
]

#: the built-in gates, registered in this order
BUILTIN_GATES = (PaperGate, FitGate, BayesGate, RLCDGate, OracleGate, OracleStepGate)


@hookimpl
def modlearn_register_components(registry: Any) -> None:
    for gate in BUILTIN_GATES:
        registry.add(gate)
