"""The domain contract: every domain of ``catalogue.cases()`` keeps every promise of
``checks.py`` (ids are the domains' names; ``-k ctf-2v2`` runs one domain, ``-k resume``
one promise). The PettingZoo adapter applies to every domain, numba or Python: it
steps a Python domain through ``stratagem.domains.python``'s primitive-step functions."""

from __future__ import annotations

from contract import checks


def test_the_same_seed_gives_the_same_episodes(case, tmp_path):
    checks.same_seed_same_episodes(case, tmp_path)


def test_threads_and_workers_give_the_same_numbers(case, tmp_path):
    checks.threads_and_workers_agree(case, tmp_path)


def test_an_interrupted_run_resumes_to_the_uninterrupted_result(case, tmp_path):
    checks.interrupted_run_resumes(case, tmp_path)


def test_the_executor_replays_an_episode(case, tmp_path):
    checks.executor_replays_episodes(case, tmp_path)


def test_the_pettingzoo_adapter_passes_the_parallel_api_test(case, tmp_path):
    checks.pettingzoo_api(case, tmp_path)


def test_a_controller_file_round_trips(case, tmp_path):
    checks.controller_file_round_trips(case, tmp_path)


def test_no_return_leaves_the_reward_range(case, tmp_path):
    checks.returns_within_reward_range(case, tmp_path)
