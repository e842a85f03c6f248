"""Genomes as PyTorch modules: :class:`GenomeModule` and :func:`compile_genome`.

- :mod:`torchagent.nn.module`: one genome compiled into a stateful ``nn.Module``, and the
  one copy of a network's time step (Eq. 1-2) that the exports share.
- :mod:`torchagent.nn.program`: a whole population flattened into one block-diagonal
  program, as plain arrays.
- :mod:`torchagent.nn.population`: :class:`~torchagent.nn.population.PopulationNet`, that
  program run one time step per call on one of its backends,
  :mod:`torchagent.nn.torch_backend` (CPU or CUDA, differentiable) or
  :mod:`torchagent.nn.numba_backend` (compiled CPU loops).
"""

from torchagent.nn.module import GenomeModule, Strategy, compile_genome

__all__ = ["GenomeModule", "Strategy", "compile_genome"]
