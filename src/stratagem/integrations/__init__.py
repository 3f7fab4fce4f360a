"""Adapters from stratagem to other libraries, each an optional extra.

* ``stratagem.integrations.pettingzoo`` -- ``MacroActionParallelEnv``, a PettingZoo
  ``ParallelEnv`` over any stratagem ``Domain`` at the macro-action level
  (``pip install 'stratagem[pettingzoo]'``).

Nothing here is imported by ``import stratagem``; import the adapter you need.
"""
