"""Supervised tasks: XOR (the classic NEAT check) and small regression targets, used by the
tests and by the evolve-then-finetune demonstrations."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from torchagent.genome import Genome
from torchagent.problem import Evaluation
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


# ---------------------------------------------------------------------------- regression
def regression_dataset(grid: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """The regression task's data: ``y = (sin(theta) x2 + 1) / 2`` with
    ``theta = pi (x1 + 1) / 2``, on a ``grid x grid`` grid of ``(x1, x2)`` over [-1, 1]^2.

    The inputs lie in [-1, 1] as a scaled observation does, and the target is mapped into
    [0, 1], the range of every output activation (Eq. 1), so a perfect fit is reachable.
    ``theta`` spans half a period, so ``y`` rises with ``x2`` everywhere and a network
    without hidden nodes already fits part of it, while the product needs hidden nodes.

    Args:
        grid: points per axis, at least 2.

    Returns:
        ``(inputs, targets)``: float64 arrays of shapes ``(grid**2, 2)`` and
        ``(grid**2, 1)``, read-only.

    Raises:
        ValueError: ``grid`` is not an integer >= 2.
    """
    if isinstance(grid, bool) or not isinstance(grid, int) or grid < 2:
        raise ValueError(f"grid must be an integer >= 2, got {grid!r}")
    axis = np.linspace(-1.0, 1.0, grid)
    x1, x2 = np.meshgrid(axis, axis, indexing="ij")
    inputs = np.stack((x1.ravel(), x2.ravel()), axis=1)
    theta = np.pi * (inputs[:, 0] + 1.0) / 2.0
    targets = ((np.sin(theta) * inputs[:, 1] + 1.0) / 2.0)[:, None]
    inputs.setflags(write=False)
    targets.setflags(write=False)
    return inputs, targets


def regression_outputs(genome: Genome, inputs: np.ndarray) -> np.ndarray:
    """The network's outputs ``(rows, n_outputs)`` for each input row, each row played as
    an episode's first step (the task is stateless, as XOR)."""
    net = ReferenceNetwork(genome)
    out = []
    for row in np.asarray(inputs, dtype=np.float64).tolist():
        net.reset()
        out.append(net.step(row))
    return np.asarray(out, dtype=np.float64).reshape(len(out), genome.n_outputs)


def regression_mse(genome: Genome, inputs: np.ndarray, targets: np.ndarray) -> float:
    """Mean squared error of the network over the dataset, by the reference evaluator."""
    diff = regression_outputs(genome, inputs) - np.asarray(targets, dtype=np.float64)
    return float(np.mean(diff * diff))


class Regression:
    """Supervised regression of ``y = (sin(pi (x1 + 1) / 2) x2 + 1) / 2`` (see
    :func:`regression_dataset`), fitness ``-MSE`` over the fixed grid (at most 0).

    The data are the attributes ``inputs`` ``(rows, 2)`` and ``targets`` ``(rows, 1)``, in
    the shapes :func:`torchagent.finetune.finetune_supervised` takes, so a genome evolved
    here can be fine-tuned on the same loss. As for :class:`XOR`, every row is an episode's
    first step, where a memory node outputs a constant: evolve with ``memory=False``.

    Args:
        grid: points per axis of the input grid, at least 2.

    Raises:
        ValueError: ``grid`` is not an integer >= 2.
    """

    n_inputs = 2
    n_outputs = 1

    def __init__(self, grid: int = 7) -> None:
        self.inputs, self.targets = regression_dataset(grid)

    def mse(self, genome: Genome) -> float:
        """The genome's mean squared error over the dataset (the reference evaluator's)."""
        return regression_mse(genome, self.inputs, self.targets)

    def evaluate(
        self, genomes: Sequence[Genome], rng: np.random.Generator, state: dict[str, Any]
    ) -> Evaluation:
        del rng, state  # a deterministic, stateless task
        fitness = [-self.mse(g) for g in genomes]
        return Evaluation(fitness, episodes=len(self.inputs) * len(genomes))
