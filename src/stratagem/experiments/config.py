"""The settings of the paper's experiments (``stratagem.experiments.paper.reproduce``).

One frozen dataclass, ``ReproduceConfig``: the game, the G-DICE settings of the
stratagems and of fusion, the stratagems' polish, pi(u) and the evaluation budget, each field with its
default and the measurement that chose it. ``stratagem.experiments.paper`` runs
it and ``stratagem.experiments.fitness`` reads it; both import it from here.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

from stratagem.adversary import DEFAULT_STAY
from stratagem.domains.ctf import CTFConfig
from stratagem.fusion import DEFAULT_SWITCH_PRIOR
from stratagem.gdice import GDiceConfig
from stratagem.polish import PolishConfig


@dataclass(frozen=True)
class ReproduceConfig:
    """Settings of the paper's experiments (defaults: the full run; on the carry-home game
    about 40 minutes on 2 idle cores, its games about ten times longer than version 2's)."""

    team_size: int = 3  # robots per team (3v3 as in the paper); sets the game's n_blue, n_red
    game: CTFConfig = field(default_factory=CTFConfig)  # the capture-the-flag game (today's:
    # the flag carried home; ``version2()`` / ctf-v2.toml: the old touch rule, to compare)
    horizon: int = 100  # primitive steps per episode
    seeds: int = 3  # G-DICE training seeds per learning curve (Figures 3-4), best one kept
    select_episodes: int = 5000  # the best seed: paired over this many validation episodes
    # G-DICE for each stratagem. Common random numbers: every sample of an iteration
    # meets the same episodes, so the elites are chosen on paired differences, not
    # on which sample drew the easy games (one CTF episode's return has s.d. ~350).
    # update="read": of a node's 64 observation rows an episode reads a few; with the
    # paper's update the untested rows drifted onto chance choices, and the observing C1
    # scored 100 on average over five G-DICE seeds against 224 for its blind twin; with
    # "read" 196 against 230 (no polish; C1 read minus paper +96.6 [+25.0, +168.2] over the
    # seeds; with the polish not shown: docs/experiments/2026-12-ctf-version-2.md, "The optimiser").
    # tied_iterations = iterations: G-DICE samples only controllers that ignore what they
    # see (the macro-action structure), then the polish climbs among those and afterwards
    # over every observation's row. Untied, G-DICE and the polish lost the structure in
    # the 64 rows per node and the blind twin beat C1
    # (docs/experiments/2026-12-ctf-version-2.md, "The optimiser").
    stratagem: GDiceConfig = field(default_factory=lambda: GDiceConfig(
        n_nodes=4, iterations=150, n_samples=100, n_elites=10, alpha=0.2, n_episodes=100,
        final_episodes=500, crn=True, update="read", tied_iterations=150))
    # G-DICE for fusion (n_nodes is set by the stratagems). Fused controllers differ from
    # one another by a few switches, worth 10-20 points against a paired s.d. of ~250 per
    # episode: with 160 episodes a sample the elites were chosen by noise (C(w) recovered
    # 0.08 of the informed gap at master seed 0); with 640, 0.60 / 0.66 / 0.40 over three
    # fusion seeds of the same stratagems.
    # restart=False: fusion's prior (0.9 on the own edge) starts below G-DICE's collapse
    # entropy (share 0.22 < 0.5), so any 10-iteration stall restarted it from the uniform
    # distribution, the prior lost, and the rest of the budget went to random switches
    # (C(w) without minus with restarts, paired, 20000 episodes: +0.0 to +67.1 per fusion
    # seed, never below 0; +14.7 [+5.2, +24.2] over master seeds 0-4, on the version-2
    # game; docs/experiments/2026-12-ctf-version-2.md, "Fusion without restarts";
    # benchmarks/probe_fusion_restart.py).
    fusion: GDiceConfig = field(default_factory=lambda: GDiceConfig(
        iterations=70, n_samples=100, n_elites=10, alpha=0.2, n_episodes=640,
        final_episodes=500, crn=True, restart=False))
    # The polish after each stratagem's (and the blind twin's) G-DICE, as ``train`` runs it
    # (its seed is the G-DICE seed; its budget a share of G-DICE's simulations, mc_share).
    polish: PolishConfig = field(default_factory=PolishConfig)
    switch_prior: float = DEFAULT_SWITCH_PRIOR  # prior mass on inter-controller transitions
    n_training_weights: int = 32  # m: u(1..m) drawn from pi(u) for C(w-hat) (Theorem 1's
    # eps = 0 gap is below 1 from m = 23 on, so its check can fail)
    n_unseen_weights: int = 20  # unseen u for Table 3 (the report shows the first six as
    # the paper's table, the claim uses them all)
    concentration: float = 1.0  # pi(u): Dirichlet concentration on every tactic
    stay: float = DEFAULT_STAY  # pi(u): extra concentration on keeping the current tactic (with 8,
    # switches came so often that knowing the current tactic was worth nothing:
    # docs/experiments/2026-12-ctf-version-2.md)
    eval_episodes: int = 20000  # episodes per table cell and per fitness measurement: a paired
    # difference of CTF returns has s.d. ~500 (wins and losses are +-500), so 20000 resolve an
    # effect of 18 points at 5 s.e. (5000: 35 points)
    answer_episodes: int = 4000  # paired episodes of the answers stream on which the informed
    # team's answers to switches are learned (fitness: what answering is worth)
    delta: float = 0.1  # failure probability of Theorem 1
    seed: int = 0  # master seed: switching weights, G-DICE seeds, evaluation
    blind_control: bool = True  # train the blind stratagem of the fitness check

    @classmethod
    def quick(cls) -> ReproduceConfig:
        """A small version that shows the pipeline end to end: 30-40 s on 2 idle cores once
        numba's cache is warm (five runs, 24 December 2026)."""
        return cls(
            seeds=2,
            stratagem=GDiceConfig(n_nodes=3, iterations=12, n_samples=30, n_elites=4, alpha=0.3,
                                  n_episodes=30, final_episodes=200, crn=True, update="read",
                                  tied_iterations=12),
            fusion=GDiceConfig(iterations=10, n_samples=30, n_elites=4, alpha=0.3,
                               n_episodes=40, final_episodes=200, crn=True, restart=False),
            # few restarts and node insertions: on this budget most restarts ended at once,
            # and enumerating 3000 insertions per climb took longer than the climbs
            polish=PolishConfig(restarts=4, insert_limit=300),
            n_training_weights=4, n_unseen_weights=6, eval_episodes=1000, select_episodes=500,
            answer_episodes=300,
        )

    def ctf(self) -> CTFConfig:
        """The game played: ``game`` with ``team_size`` robots a side."""
        return replace(self.game, n_blue=self.team_size, n_red=self.team_size)

    def to_dict(self) -> dict:
        """Plain nested dict (TOML-able)."""
        return asdict(self)
