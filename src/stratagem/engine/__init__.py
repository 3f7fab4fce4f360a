"""The batch simulation engine (DESIGN.md §5)."""

from stratagem.engine.simulate import (
    FINAL_ITERATION,
    Reads,
    SimResult,
    Trace,
    count_reads,
    simulate,
    simulate_local,
    simulate_stochastic,
    trace,
)

__all__ = [
    "FINAL_ITERATION", "Reads", "SimResult", "Trace", "count_reads", "simulate", "simulate_local",
    "simulate_stochastic", "trace",
]
