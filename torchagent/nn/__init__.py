"""Genomes as PyTorch modules: :class:`GenomeModule` and :func:`compile_genome`."""

from torchagent.nn.module import GenomeModule, Strategy, compile_genome

__all__ = ["GenomeModule", "Strategy", "compile_genome"]
