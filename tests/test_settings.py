"""Every evaluation setting has one owner, the problem, and takes effect when set through
the public API: on the compiled classic-control envs and on ``gymnasium.vector``."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from problems.control import make_problem
from torchagent import registry
from torchagent.config import AgentConfig
from torchagent.evaluation import EpisodicProblem
from torchagent.evolution import Agent
from torchagent.initialization import initial_population
from torchagent.innovation import InnovationRegistry

PATHS = {"compiled": {}, "gymnasium.vector": {"vector": True}}


def evaluate(problem: EpisodicProblem, n: int = 12) -> tuple[Any, dict[str, Any]]:
    n_in, n_out = problem.n_inputs, problem.n_outputs
    genomes = initial_population(
        n, n_in, n_out, InnovationRegistry(n_in, n_out), np.random.default_rng(4)
    )
    state: dict[str, Any] = {}
    return problem.evaluate(genomes, np.random.default_rng(0), state), state


@pytest.fixture(params=sorted(PATHS))
def path(request: pytest.FixtureRequest) -> dict[str, Any]:
    return PATHS[request.param]


def test_the_path_is_the_one_named(path: dict[str, Any]) -> None:
    env = make_problem("CartPole-v1", **path).make_env(2)
    try:
        assert ("GymVectorEnv" in type(env).__name__) == bool(path)
    finally:
        getattr(env, "close", lambda: None)()


def test_scenarios(path: dict[str, Any]) -> None:
    ev, state = evaluate(make_problem("CartPole-v1", scenarios=3, progressive=False, **path))
    assert len(state["scenario_seeds"]) == 3 and ev.episodes == 12 * 3
    ev, state = evaluate(make_problem("CartPole-v1", scenarios=2, progressive=False, **path))
    assert len(state["scenario_seeds"]) == 2 and ev.episodes == 12 * 2


def test_progressive(path: dict[str, Any]) -> None:
    full, _ = evaluate(make_problem("CartPole-v1", progressive=False, **path))
    prog, _ = evaluate(make_problem("CartPole-v1", progressive=True, **path))
    assert full.episodes == 12 * 5
    assert 12 <= prog.episodes < full.episodes  # random genomes fail scenarios and stop


def test_progress_threshold(path: dict[str, Any]) -> None:
    lax, _ = evaluate(make_problem("CartPole-v1", progress_threshold=0.3, **path))
    strict, _ = evaluate(make_problem("CartPole-v1", progress_threshold=1.0, **path))
    assert strict.episodes < lax.episodes


def test_scale_observations(path: dict[str, Any]) -> None:
    # CartPole's position and angle have finite bounds: scaled, the networks see other
    # inputs, so some genome acts otherwise and scores otherwise.
    scaled, _ = evaluate(make_problem("CartPole-v1", progressive=False, **path))
    raw, _ = evaluate(
        make_problem("CartPole-v1", progressive=False, scale_observations=False, **path)
    )
    assert scaled.episodes == raw.episodes
    assert list(scaled.fitness) != list(raw.fitness)


def test_the_registry_builds_with_the_settings_and_refuses_unknown_ones() -> None:
    spec = registry.get("cartpole")
    problem = spec.build({"scenarios": 2})
    assert isinstance(problem, EpisodicProblem)
    assert problem.settings == {**spec.settings, "scenarios": 2}
    assert registry.get("acrobot").build().settings["progressive"] is False
    with pytest.raises(ValueError, match="problem 'cartpole' has no evaluation setting treshold"):
        spec.build({"treshold": 0.5})
    with pytest.raises(ValueError, match="problem 'xor' has no evaluation setting scenarios"):
        registry.get("xor").build({"scenarios": 3})


def test_a_run_records_its_settings_and_refuses_to_resume_with_others() -> None:
    config = AgentConfig(population_size=10, generations=2)
    agent = Agent(make_problem("CartPole-v1", scenarios=3), config, seed=0)
    agent.step()
    assert len(agent.state.problem_state["scenario_seeds"]) == 3
    assert agent.state.problem_settings["scenarios"] == 3
    Agent.from_state(agent.state, make_problem("CartPole-v1", scenarios=3))  # the same: fine
    with pytest.raises(ValueError, match=r"scenarios = 4 \(the run: 3\)"):
        Agent.from_state(agent.state, make_problem("CartPole-v1", scenarios=4))
