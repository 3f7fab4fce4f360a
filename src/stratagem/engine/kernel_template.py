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

The loop is written out four times (a batch of deterministic controllers, one
stochastic controller, one recorded episode, the node and row reads of a batch:
``count_reads``; the first runs two episodes side by side, ``evaluate``), and a fifth
time for domains whose opponents switch among hidden regimes (``regime_episodes``, the
template's last part, kept only where the domain module has the regime functions) on
purpose: folding them into one loop that takes the policy as a function argument
makes numba refuse to cache the kernels ("uses dynamic globals", probed with numba
0.68), and a loop with flags for each case puts branches in the hot path. Change
them all together.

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

``evaluate`` steps two episodes in turn in one loop: one episode's step
is a chain of dependent loads (node, action, state, draw, observation, next node)
that leaves the core idle; a second, independent chain fills it. With the tabular
domain's branch-free draws (``domains.tabular._count_draw``, without which a
mispredicted branch every draw stalls both chains), measured with 1 thread, CPU
time, 100 random 3-node controllers x 1000 episodes x 100 steps: Dec-Tiger 35 ->
73 M steps/s, recycling 57 -> 71 M, broadcast channel 62 -> 71 M; capture the flag
unchanged (2.7 M); the same numbers for the same seed. More lanes gained nothing
(3, 4, 8 lanes: 65-69 M on Dec-Tiger).
"""

import numpy as np
from DOMAIN_MODULE import make_state, reset, snapshot, step  # noqa: F401  (replaced)
from numba import njit, prange

from stratagem.engine.rng import categorical_cdf, stream_key


@njit(cache=True, inline="always")
def _advance(params, action, nxt, ui, rng, state, node, act, started, obs, done):
    """One primitive step of an episode of sample ``ui``; returns (reward, terminal).

    Agents whose macro-action ended move to their next node and start its action.
    """
    reward, terminal = step(params, state, act, started, obs, done, rng)
    if not terminal:
        for k in range(act.shape[0]):
            if done[k]:
                nk = nxt[ui, k, np.uintp(node[k]), np.uintp(obs[k])]
                node[k] = nk
                act[k] = action[ui, k, np.uintp(nk)]
                started[k] = True
            else:
                started[k] = False
    return reward, terminal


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

    Each loop iteration runs two episodes (j = 2g and 2g + 1, of any samples) step by
    step in turn: an episode is one long chain of dependent loads, and two independent
    chains let the processor overlap them. Each episode's numbers are those of the
    episode run alone: the same stream, the same operations in the same order. The
    lanes' arrays are made here, not returned by a helper: a helper returning the seven
    arrays as a tuple cost a tenth of the speed (67 against 73 M steps/s on Dec-Tiger).
    """
    n_samples = action.shape[0]
    n_agents = action.shape[1]
    total = n_samples * n_episodes
    returns = np.empty(total, dtype=np.float64)
    lengths = np.empty(total, dtype=np.int64)
    for g in prange((total + 1) // 2):
        ja = 2 * g
        jb = ja + 1
        has_b = jb < total  # an odd total leaves the last iteration one episode
        ia = ja // n_episodes
        ib = jb // n_episodes if has_b else ia
        key_a = stream_key(seed, iteration, 0 if crn else offset + ia, ja - ia * n_episodes)
        key_b = stream_key(seed, iteration, 0 if crn else offset + ib, jb - ib * n_episodes)
        ua = np.uintp(ia)  # unsigned indices: no negative-index wrap-around in the step loop
        ub = np.uintp(ib)
        rng_a = np.empty(1, dtype=np.uint64)
        rng_b = np.empty(1, dtype=np.uint64)
        rng_a[0] = key_a
        rng_b[0] = key_b
        state_a = make_state(params)
        state_b = make_state(params)
        reset(params, state_a, rng_a)
        if has_b:
            reset(params, state_b, rng_b)
        node_a = np.empty(n_agents, dtype=np.int64)
        node_b = np.empty(n_agents, dtype=np.int64)
        act_a = np.empty(n_agents, dtype=np.int64)
        act_b = np.empty(n_agents, dtype=np.int64)
        started_a = np.ones(n_agents, dtype=np.bool_)
        started_b = np.ones(n_agents, dtype=np.bool_)
        obs_a = np.zeros(n_agents, dtype=np.int64)
        obs_b = np.zeros(n_agents, dtype=np.int64)
        done_a = np.zeros(n_agents, dtype=np.bool_)
        done_b = np.zeros(n_agents, dtype=np.bool_)
        for k in range(n_agents):
            node_a[k] = start[ia, k]
            act_a[k] = action[ia, k, node_a[k]]
            node_b[k] = start[ib, k]
            act_b[k] = action[ib, k, node_b[k]]
        total_a = 0.0
        total_b = 0.0
        weight_a = 1.0
        weight_b = 1.0
        t_a = 0
        t_b = 0
        live_a = horizon > 0
        live_b = has_b and horizon > 0
        while live_a or live_b:
            if live_a:
                reward, terminal = _advance(params, action, nxt, ua, rng_a, state_a, node_a,
                                            act_a, started_a, obs_a, done_a)
                total_a += weight_a * reward
                weight_a *= discount
                t_a += 1
                live_a = not terminal and t_a < horizon
            if live_b:
                reward, terminal = _advance(params, action, nxt, ub, rng_b, state_b, node_b,
                                            act_b, started_b, obs_b, done_b)
                total_b += weight_b * reward
                weight_b *= discount
                t_b += 1
                live_b = not terminal and t_b < horizon
        returns[ja] = total_a
        lengths[ja] = t_a
        if has_b:
            returns[jb] = total_b
            lengths[jb] = t_b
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


@njit(parallel=True, cache=True, error_model="numpy")
def count_reads(params, action, nxt, start, n_episodes, horizon, discount, seed, iteration, crn,
                offset):
    """How often each sample's episodes enter each node and read each next-node row.

    The episodes of ``evaluate`` with the same arguments (the same streams, the same
    steps), counted instead of scored: ``entries`` (N, agents, nodes) counts the start
    node and every node moved to; ``reads`` (N, agents, nodes, obs) counts every look-up
    ``nxt[i, k, node, obs]``. One sample per loop iteration (each owns its counts).
    """
    n_samples = action.shape[0]
    n_agents = action.shape[1]
    entries = np.zeros((n_samples, n_agents, action.shape[2]), dtype=np.int64)
    reads = np.zeros(nxt.shape, dtype=np.int64)
    for i in prange(n_samples):
        ui = np.uintp(i)
        for e in range(n_episodes):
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
                entries[i, k, node[k]] += 1
            t = 0
            while t < horizon:
                reward, terminal = step(params, state, act, started, obs, done, rng)
                t += 1
                if terminal:
                    break
                for k in range(n_agents):
                    if done[k]:
                        reads[i, k, np.uintp(node[k]), np.uintp(obs[k])] += 1
                        nk = nxt[ui, k, np.uintp(node[k]), np.uintp(obs[k])]
                        node[k] = nk
                        act[k] = action[ui, k, np.uintp(nk)]
                        entries[i, k, np.uintp(nk)] += 1
                        started[k] = True
                    else:
                        started[k] = False
    return entries, reads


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


# === regimes: for domains whose opponents switch among hidden regimes ===
# ``stratagem.engine.kernel`` keeps this part only for a domain module that defines the
# three functions imported below (capture the flag: ``domains.ctf.sim``):
# ``regime_counts(params)`` -> (opponents, regimes), ``opponent_regime(params, state, j)``
# (opponent j's regime: its team tactic) and ``opponent_behaviour(params, state, j)`` (what
# it plays in it: a regime change that keeps it changes nothing on the field).
from DOMAIN_MODULE import opponent_behaviour, opponent_regime, regime_counts  # noqa: E402, F401


@njit(cache=True)
def _plurality(params, state, n_opp, n_s, last_entry):
    """The regime most opponents are in (ties: the one entered last, then the lowest)."""
    best, best_n, best_last = 0, -1, -1
    for s in range(n_s):
        c = 0
        for j in range(n_opp):
            if opponent_regime(params, state, j) == s:
                c += 1
        if c > best_n or (c == best_n and last_entry[s] > best_last):
            best, best_n, best_last = s, c, last_entry[s]
    return best


@njit(parallel=True, cache=True, error_model="numpy")
def regime_episodes(params, action, nxt, start, owner, entry, answer, match, informed,
                    n_episodes, horizon, discount, seed, iteration, trace, MAX_EVENTS):
    """Episodes of one joint controller that also follow the opponents' regimes.

    The episodes of ``evaluate`` (sample 0's streams, as with common random numbers) of the
    controller ``action`` (agents, nodes), ``nxt``, ``start`` whose nodes belong to
    stratagems (``owner`` (agents, nodes)); per episode the return, the length, every change
    of an opponent's regime and of the plurality, and each robot's delay until it plays
    the stratagem ``match`` gives the new regime. With ``informed`` the team reads the
    plurality at every decision and moves to ``answer[k, node, target]`` (-1: its own
    edge) whenever its node is not in the matching stratagem; it starts in
    ``entry[match[s]]`` for the starting regime s. ``trace`` keeps each robot's stratagem
    after every step. ``stratagem.domains.ctf.measure`` documents every output.
    """
    n_agents = action.shape[0]
    n_red, n_s = regime_counts(params)
    returns = np.empty(n_episodes, dtype=np.float64)
    lengths = np.empty(n_episodes, dtype=np.int64)
    first = np.full(n_episodes, -1, dtype=np.int64)
    n_switch = np.zeros(n_episodes, dtype=np.int64)
    n_index = np.zeros(n_episodes, dtype=np.int64)  # team-index changes, own tactic or not
    delays = np.full((n_episodes, MAX_EVENTS, n_agents), -2, dtype=np.int64)
    ev_from = np.full((n_episodes, MAX_EVENTS), -1, dtype=np.int64)
    ev_to = np.full((n_episodes, MAX_EVENTS), -1, dtype=np.int64)
    ev_step = np.full((n_episodes, MAX_EVENTS), -1, dtype=np.int64)
    team_step = np.full((n_episodes, MAX_EVENTS), -1, dtype=np.int64)
    team_to = np.full((n_episodes, MAX_EVENTS), -1, dtype=np.int64)
    team_own = np.zeros((n_episodes, MAX_EVENTS), dtype=np.bool_)
    start_tactic = np.empty(n_episodes, dtype=np.int64)
    # owner of each robot's node after the decisions of step t (t = 0: the start); -1 after
    # the end. Only when ``trace`` (the placebo detection measure needs it)
    owners = np.full((n_episodes if trace else 1, horizon + 1, n_agents), -1, dtype=np.int8)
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
        prev = np.empty(n_red, dtype=np.int64)
        prev_tac = np.empty(n_red, dtype=np.int64)
        last_entry = np.full(n_s, -1, dtype=np.int64)
        for j in range(n_red):
            prev[j] = opponent_regime(params, state, j)
            prev_tac[j] = opponent_behaviour(params, state, j)
        start_tactic[e] = _plurality(params, state, n_red, n_s, last_entry)
        playing = start_tactic[e]  # the opponents' team tactic (the plurality) now
        n_team = 0
        target = match[start_tactic[e]]
        for k in range(n_agents):
            node[k] = entry[target, k] if informed else start[k]
            act[k] = action[k, node[k]]
            if trace:
                owners[e, 0, k] = owner[k, node[k]]
        # open detection events: (event slot, opponent, target stratagem, step)
        ev_open = np.zeros(MAX_EVENTS, dtype=np.bool_)
        ev_opp = np.zeros(MAX_EVENTS, dtype=np.int64)
        ev_tgt = np.zeros(MAX_EVENTS, dtype=np.int64)
        ev_t = np.zeros(MAX_EVENTS, dtype=np.int64)
        n_ev = 0
        total = 0.0
        weight = 1.0
        t = 0
        while t < horizon:
            reward, terminal = step(params, state, act, started, obs, done, rng)
            total += weight * reward
            weight *= discount
            t += 1
            own_changed = False
            for j in range(n_red):
                s_now = opponent_regime(params, state, j)
                if s_now != prev[j]:
                    last_entry[s_now] = t
                    n_index[e] += 1
                    tac_now = opponent_behaviour(params, state, j)
                    if tac_now == prev_tac[j]:  # a new team index, the same own tactic:
                        prev[j] = s_now  # nothing changed on the field, no switch counted
                        continue
                    prev_tac[j] = tac_now
                    own_changed = True
                    if first[e] < 0:
                        first[e] = t
                    n_switch[e] += 1
                    for v in range(n_ev):  # opponent j switched again: censor its open events
                        if ev_open[v] and ev_opp[v] == j:
                            ev_open[v] = False
                            for k in range(n_agents):
                                if delays[e, v, k] == -2:
                                    delays[e, v, k] = -1
                    if n_ev < MAX_EVENTS:
                        ev_open[n_ev] = True
                        ev_opp[n_ev] = j
                        ev_tgt[n_ev] = match[s_now]
                        ev_t[n_ev] = t
                        ev_from[e, n_ev] = prev[j]
                        ev_to[e, n_ev] = s_now
                        ev_step[e, n_ev] = t
                        for k in range(n_agents):  # already there
                            if owner[k, node[k]] == ev_tgt[n_ev]:
                                delays[e, n_ev, k] = 0
                        n_ev += 1
                    prev[j] = s_now
            now = _plurality(params, state, n_red, n_s, last_entry)
            if now != playing:  # the opponents' team tactic changed (a team switch where
                if n_team < MAX_EVENTS:  # some opponent's own tactic changed with it)
                    team_step[e, n_team] = t
                    team_to[e, n_team] = now
                    team_own[e, n_team] = own_changed
                    n_team += 1
                playing = now
            if terminal or t == horizon:  # no decision after the game's last step
                break
            if informed:
                target = match[now]
            for k in range(n_agents):
                if done[k]:
                    if (informed and owner[k, node[k]] != target
                            and answer[k, node[k], target] >= 0):
                        node[k] = answer[k, node[k], target]
                    else:
                        node[k] = nxt[k, node[k], obs[k]]
                    act[k] = action[k, node[k]]
                    started[k] = True
                else:
                    started[k] = False
                if trace:
                    owners[e, t, k] = owner[k, node[k]]
            for v in range(n_ev):
                if ev_open[v]:
                    still = False
                    for k in range(n_agents):
                        if delays[e, v, k] == -2:
                            if owner[k, node[k]] == ev_tgt[v]:  # plays it from t + 1
                                delays[e, v, k] = t - ev_t[v] + 1
                            else:
                                still = True
                    ev_open[v] = still
        for v in range(n_ev):  # the game ended first
            for k in range(n_agents):
                if delays[e, v, k] == -2:
                    delays[e, v, k] = -1
        returns[e] = total
        lengths[e] = t
    return (returns, lengths, first, n_switch, delays, ev_from, ev_to, start_tactic, ev_step,
            team_step, team_to, team_own, owners, n_index)
