"""Supervised tasks: XOR (the classic NEAT check) and small regression targets, used by the
tests and by the evolve-then-finetune demonstrations."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from torchagent.evolution import Evaluation
from torchagent.genome import Genome
from torchagent.reference import ReferenceNetwork

XOR_INPUTS = ((0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0))
XOR_TARGETS = (0.0, 1.0, 1.0, 0.0)


def xor_outputs(genome: Genome) -> list[float]:
    """The network's output for the four XOR cases, each as an episode's first step (so
    memory nodes see a zero derivative and the task stays stateless)."""
    out = []
    net = ReferenceNetwork(genome)
    for x in XOR_INPUTS:
        net.reset()
        out.append(net.step(x)[0])
    return out


def xor_solved(genome: Genome) -> bool:
    """All four outputs on the right side of 0.5."""
    return all(
        (y > 0.5) == (t > 0.5) for y, t in zip(xor_outputs(genome), XOR_TARGETS, strict=True)
    )


class XOR:
    """XOR with fitness 4 - sum of squared errors (NEAT's), in [0, 4].

    Every case is played as the first step of an episode, so the task is stateless; a
    memory node then sees a zero derivative and outputs a constant (0.5 for a sigmoid),
    which puts any network whose output node has memory on the fitness-3 plateau. Evolve
    XOR with ``memory=False`` (the registry's default for it).
    """

    n_inputs = 2
    n_outputs = 1

    def evaluate(
        self, genomes: Sequence[Genome], rng: np.random.Generator, state: dict[str, Any]
    ) -> Evaluation:
        del rng, state  # a deterministic, stateless task
        fitness = []
        for g in genomes:
            err = sum((y - t) ** 2 for y, t in zip(xor_outputs(g), XOR_TARGETS, strict=True))
            fitness.append(4.0 - err)
        return Evaluation(fitness, episodes=4 * len(genomes))
