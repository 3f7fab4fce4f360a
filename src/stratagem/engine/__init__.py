"""The batch simulation engine (DESIGN.md §5)."""

from stratagem.engine.simulate import (
    FINAL_ITERATION,
    SimResult,
    Trace,
    simulate,
    simulate_local,
    simulate_stochastic,
    trace,
)

__all__ = [
    "FINAL_ITERATION", "SimResult", "Trace", "simulate", "simulate_local",
    "simulate_stochastic", "trace",
]
