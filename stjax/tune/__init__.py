"""Gain tuning: a library API for any plant and controller, the presets behind ``stjax tune``, and their pieces.

::

    import stjax.tune as st
    prob = st.TuningProblem(plant, task, family, controller, params0, horizon=2.0, dt=1e-3, bounds=..., constraint=...)
    res = st.tune(prob, method="zo-adam", iterations=30, batch=16, key=jax.random.PRNGKey(0))
    st.evaluate(prob, res.params, n=1024, key=jax.random.PRNGKey(1), horizon=19.0)
    st.preset("arm-st")          # the certified arm problem of ``stjax tune arm-st``

``docs/tuning.md`` has the objective, the estimators and the measured runs.
"""

from .problem import BoxParameterisation, FunctionParameterisation, Objective, Parameterisation, TuningProblem
from .tuner import METHODS, TuningResult, evaluate, tune
from .presets import PRESETS, preset, run_preset

__all__ = ["TuningProblem", "Objective", "Parameterisation", "BoxParameterisation", "FunctionParameterisation",
           "tune", "evaluate", "TuningResult", "METHODS", "preset", "PRESETS", "run_preset"]
