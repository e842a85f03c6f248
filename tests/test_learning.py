"""AGENT learns control tasks through the batched evaluator.

The full runs are marked ``slow`` (``python -m pytest -m slow``); the default suite runs a
reduced form of each.
"""

from __future__ import annotations

import pytest

from problems.control import make_problem
from torchagent.config import AgentConfig
from torchagent.evaluation.seeds import held_out_seeds
from torchagent.evolution import Agent


def cartpole_generations(seed: int, population: int = 100, limit: int = 20) -> int | None:
    """The generation at which the champion scores the 500-step maximum on every one of its
    scenarios (fitness 500), or None within ``limit``."""
    agent = Agent(
        make_problem("CartPole-v1"),
        AgentConfig(population_size=population, generations=limit),
        seed=seed,
    )
    for _ in range(limit):
        stats = agent.step()
        if stats["fitness/best_so_far"] >= 500.0:
            return agent.state.generation
    return None


def acrobot_test_return(seed: int, population: int, generations: int) -> float:
    """Mean return of the champion over 100 test starts (never trained or validated on),
    with the registry's evaluation for acrobot (every genome plays every scenario)."""
    problem = make_problem("Acrobot-v1", progressive=False)
    config = AgentConfig(population_size=population, generations=generations)
    agent = Agent(problem, config, seed=seed)
    agent.run(generations)
    champion = agent.state.champion
    assert champion is not None
    seeds = held_out_seeds(100, seed)
    return float(problem.episode_returns(champion, seeds).mean())


def test_cartpole_is_balanced_reduced() -> None:
    assert cartpole_generations(0, population=60, limit=10) is not None


def test_acrobot_improves_on_test_starts_reduced() -> None:
    # A random policy rarely swings up within 500 steps (returns near -500); ten
    # generations at population 60 already do much better on unseen starts.
    assert acrobot_test_return(0, population=60, generations=10) > -250.0


@pytest.mark.slow
def test_cartpole_reaches_500_within_20_generations_in_4_of_5_seeds() -> None:
    solved = [cartpole_generations(seed) for seed in range(5)]
    print("CartPole-v1 generations to 500:", solved)
    assert sum(s is not None for s in solved) >= 4, solved


@pytest.mark.slow
def test_acrobot_champion_beats_minus_100_on_unseen_seeds() -> None:
    means = [acrobot_test_return(seed, population=200, generations=50) for seed in range(3)]
    print("Acrobot-v1 champions, 100 unseen episodes each, mean returns:", means)
    assert all(m > -100.0 for m in means), means
