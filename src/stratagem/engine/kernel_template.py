"""The one rollout loop of stratagem, generic over domains (DESIGN.md §5).

This file is a template: ``stratagem.engine.kernel`` copies it with the line
naming the placeholder module DOMAIN_MODULE pointing at a domain's module, so numba can
cache the compiled kernels on disk per domain. Never import it directly.

The loop is event-driven (MacDec-POMDP semantics): every agent runs its current
macro-action; only when the domain reports ``done[k]`` does agent k read its
macro-observation, move to its controller's next node and start that node's
macro-action. A tabular Dec-POMDP ends every action every step.

Every episode's randomness comes from ``stream_key(seed, iteration, i, e)``
(``i`` is 0 for all samples with common random numbers), and every episode
writes its own output slot, so the results are the same for any thread count.

The loop is written out three times (a batch of deterministic controllers, one
stochastic controller, one recorded episode) on purpose: folding them into one
loop that takes the policy as a function argument makes numba refuse to cache
the kernels ("uses dynamic globals", probed with numba 0.68), and a loop with
flags for each case puts branches in the hot path. Change all three together.

Table indices read from arrays (nodes, observations) are cast to ``np.uintp``
before indexing: numba then skips the negative-index wrap-around it adds for
signed integers, which sits on the step loop's chain of dependent loads (every
index is in range: ``simulate`` checks the tables). Measured with 1 thread, CPU
time, 100 random 3-node controllers x 200 episodes x 100 steps: Dec-Tiger 31 ->
33 M steps/s, recycling 47 -> 56 M, broadcast channel 51 -> 60 M (with the same
cast in ``domains.tabular.step``); the same numbers for the same seed.

``error_model="numpy"`` drops numba's Python-style zero-division checks from the
hot loop (measured on Dec-Tiger: 13 -> 22 M steps/s on one thread); a domain's
``step`` compiled with ``inline="always"`` gains again (22 -> 25 M, 43 -> 58 M on
two threads), because numba then optimises it together with the loop.
"""

import numpy as np
from DOMAIN_MODULE import make_state, reset, snapshot, step  # noqa: F401  (replaced)
from numba import njit, prange

from stratagem.engine.rng import categorical_cdf, stream_key


@njit(parallel=True, cache=True, error_model="numpy")
def evaluate(params, action, nxt, start, n_episodes, horizon, discount, seed, iteration, crn,
             offset):
    """Returns and lengths of ``n_episodes`` of each deterministic joint controller.

    action: (N, agents, nodes) int64 -- macro-action of each node
    nxt:    (N, agents, nodes, obs) int64 -- next node after each macro-observation
    start:  (N, agents) int64 -- start node
    offset: stream index of sample 0 (a chunk of a larger batch keeps its global indices)
    returns (N * n_episodes,) float64 discounted returns, (N * n_episodes,) int64 steps,
    sample-major (episode e of sample i at i * n_episodes + e).
    """
    n_samples = action.shape[0]
    n_agents = action.shape[1]
    total = n_samples * n_episodes
    returns = np.empty(total, dtype=np.float64)
    lengths = np.empty(total, dtype=np.int64)
    for j in prange(total):
        i = j // n_episodes
        e = j - i * n_episodes
        ui = np.uintp(i)  # unsigned indices: no negative-index wrap-around in the step loop
        rng = np.empty(1, dtype=np.uint64)
        rng[0] = stream_key(seed, iteration, 0 if crn else offset + i, e)
        state = make_state(params)
        reset(params, state, rng)
        node = np.empty(n_agents, dtype=np.int64)
        act = np.empty(n_agents, dtype=np.int64)
        started = np.ones(n_agents, dtype=np.bool_)
        obs = np.zeros(n_agents, dtype=np.int64)
        done = np.zeros(n_agents, dtype=np.bool_)
        for k in range(n_agents):
            node[k] = start[i, k]
            act[k] = action[i, k, node[k]]
        total_reward = 0.0
        weight = 1.0
        t = 0
        while t < horizon:
            reward, terminal = step(params, state, act, started, obs, done, rng)
            total_reward += weight * reward
            weight *= discount
            t += 1
            if terminal:
                break
            for k in range(n_agents):
                if done[k]:
                    nk = nxt[ui, k, np.uintp(node[k]), np.uintp(obs[k])]
                    node[k] = nk
                    act[k] = action[ui, k, np.uintp(nk)]
                    started[k] = True
                else:
                    started[k] = False
        returns[j] = total_reward
        lengths[j] = t
    return returns, lengths


@njit(parallel=True, cache=True, error_model="numpy")
def evaluate_stochastic(params, action_cdf, next_cdf, start_cdf, n_episodes, horizon, discount,
                        seed, iteration):
    """Returns of one stochastic joint controller (a distribution used as a policy).

    action_cdf: (agents, nodes, actions) cumulative P(action | node)
    next_cdf:   (agents, nodes, obs, nodes) cumulative P(next node | node, obs)
    start_cdf:  (agents, nodes) cumulative P(start node)
    Each agent draws its action on entering a node and its next node on each
    macro-observation, from the same episode stream as the simulator.
    """
    n_agents = action_cdf.shape[0]
    returns = np.empty(n_episodes, dtype=np.float64)
    lengths = np.empty(n_episodes, dtype=np.int64)
    for e in prange(n_episodes):
        rng = np.empty(1, dtype=np.uint64)
        rng[0] = stream_key(seed, iteration, 0, e)
        state = make_state(params)
        reset(params, state, rng)
        node = np.empty(n_agents, dtype=np.int64)
        act = np.empty(n_agents, dtype=np.int64)
        started = np.ones(n_agents, dtype=np.bool_)
        obs = np.zeros(n_agents, dtype=np.int64)
        done = np.zeros(n_agents, dtype=np.bool_)
        for k in range(n_agents):
            node[k] = categorical_cdf(rng, start_cdf[k])
            act[k] = categorical_cdf(rng, action_cdf[k, node[k]])
        total_reward = 0.0
        weight = 1.0
        t = 0
        while t < horizon:
            reward, terminal = step(params, state, act, started, obs, done, rng)
            total_reward += weight * reward
            weight *= discount
            t += 1
            if terminal:
                break
            for k in range(n_agents):
                if done[k]:
                    nk = categorical_cdf(rng, next_cdf[k, np.uintp(node[k]), np.uintp(obs[k])])
                    node[k] = nk
                    act[k] = categorical_cdf(rng, action_cdf[k, np.uintp(nk)])
                    started[k] = True
                else:
                    started[k] = False
        returns[e] = total_reward
        lengths[e] = t
    return returns, lengths


@njit(cache=True, error_model="numpy")
def trace(params, action, nxt, start, horizon, discount, seed, iteration, episode, snap_size):
    """One episode of one deterministic joint controller, recorded step by step.

    action (agents, nodes), nxt (agents, nodes, obs), start (agents,).
    Returns snapshots (horizon + 1, snap_size) taken before each step and after the
    last, and per step: actions, nodes, started, done, obs (horizon, agents), rewards
    (horizon,), and the number of steps run.
    """
    n_agents = action.shape[0]
    snaps = np.zeros((horizon + 1, snap_size), dtype=np.float64)
    acts = np.zeros((horizon, n_agents), dtype=np.int64)
    nodes = np.zeros((horizon, n_agents), dtype=np.int64)
    starts = np.zeros((horizon, n_agents), dtype=np.bool_)
    dones = np.zeros((horizon, n_agents), dtype=np.bool_)
    obss = np.zeros((horizon, n_agents), dtype=np.int64)
    rewards = np.zeros(horizon, dtype=np.float64)
    rng = np.empty(1, dtype=np.uint64)
    rng[0] = stream_key(seed, iteration, 0, episode)
    state = make_state(params)
    reset(params, state, rng)
    node = np.empty(n_agents, dtype=np.int64)
    act = np.empty(n_agents, dtype=np.int64)
    started = np.ones(n_agents, dtype=np.bool_)
    obs = np.zeros(n_agents, dtype=np.int64)
    done = np.zeros(n_agents, dtype=np.bool_)
    for k in range(n_agents):
        node[k] = start[k]
        act[k] = action[k, node[k]]
    t = 0
    while t < horizon:
        snapshot(params, state, snaps[t])
        reward, terminal = step(params, state, act, started, obs, done, rng)
        acts[t] = act
        nodes[t] = node
        starts[t] = started
        dones[t] = done
        obss[t] = obs
        rewards[t] = reward
        t += 1
        if terminal:
            break
        for k in range(n_agents):
            if done[k]:
                nk = nxt[k, np.uintp(node[k]), np.uintp(obs[k])]
                node[k] = nk
                act[k] = action[k, np.uintp(nk)]
                started[k] = True
            else:
                started[k] = False
    snapshot(params, state, snaps[t])
    return snaps, acts, nodes, starts, dones, obss, rewards, t
