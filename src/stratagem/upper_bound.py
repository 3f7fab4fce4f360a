"""Upper bounds on what any joint controller can earn on a tabular Dec-POMDP.

The underlying fully observable MDP: one planner that sees the state and picks
the joint action. No decentralised, partially observed policy (a joint
controller of any size included) can do better, so its optimal value from b0
bounds every controller's value for the same discount and horizon:

    V_0 = 0,   V_t(s) = max_a [ R(s, a) + gamma * sum_s' T(s' | s, a) V_{t-1}(s') ],

with the bound ``b0 @ V_horizon`` (finite horizon, any discount, what the
simulator and ``exact_value(..., horizon=H)`` measure), or the fixed point of
the same operator (infinite horizon, discount below 1; value iteration until
the Bellman residual guarantees ``tol``). This is the "MDP" bound; the tighter
bound of the POMDP with shared observations is not computed here (it needs a
POMDP solver).
"""

from __future__ import annotations

import numpy as np

from stratagem.domains.tabular import TabularModel
from stratagem.errors import ValidationError


def mdp_values(model: TabularModel, discount: float | None = None, horizon: int | None = None,
               tol: float = 1e-9, max_iterations: int = 1_000_000) -> np.ndarray:
    """Optimal state values ``(S,)`` of the fully observable MDP (finite horizon if given)."""
    gamma = model.discount if discount is None else float(discount)
    if not 0.0 <= gamma <= 1.0:
        raise ValidationError(f"discount must lie in [0, 1], got {gamma}")
    v = np.zeros(model.n_states)
    if horizon is not None:
        if int(horizon) < 0:
            raise ValidationError(f"horizon must be non-negative, got {horizon}")
        for _ in range(int(horizon)):
            v = (model.R + gamma * (model.T @ v)).max(axis=1)
        return v
    if gamma >= 1.0:
        raise ValidationError("the infinite-horizon bound needs a discount below 1; "
                              "give a horizon instead")
    for _ in range(max_iterations):
        new = (model.R + gamma * (model.T @ v)).max(axis=1)
        gap = float(np.abs(new - v).max())
        v = new
        if gap * gamma / (1.0 - gamma) <= tol:  # distance to the fixed point
            return v + tol  # an upper bound on the fixed point, not an estimate of it
    raise ValidationError(f"value iteration did not reach {tol} in {max_iterations} sweeps")


def mdp_upper_bound(model: TabularModel, discount: float | None = None,
                    horizon: int | None = None) -> float:
    """The fully observable MDP's optimal value from b0: no joint controller does better."""
    return float(model.b0 @ mdp_values(model, discount, horizon))
