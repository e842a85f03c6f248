"""Lamarckian evolution's fine-tuning of an episodic problem's genomes
(``AgentConfig.lamarck_every``): :func:`refine`, what the engine
(:func:`torchagent.evolution.lamarck`) calls for a problem without a ``refine`` of its own.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from torchagent.evaluation import EpisodicProblem
from torchagent.finetune.gradient import finetune_control
from torchagent.genome import Genome

__all__ = ["refine"]


def refine(
    problem: EpisodicProblem,
    genomes: Sequence[Genome],
    rng: np.random.Generator,
    state: dict[str, Any],
    method: str = "gradient",
    steps: int = 20,
) -> list[Genome]:
    """Short fine-tunings of the weights, for Lamarckian evolution
    (``AgentConfig.lamarck_every``): each genome is tuned on the generation's training
    scenarios and the weights kept are those of the best mean return over them (the
    start included, so a genome no update improved comes back as itself).

    - ``"gradient"``: :func:`~torchagent.finetune.finetune_control` through
      ``differentiable_env``, one update per episode (BPTT over the whole episode,
      gradient norm clipped at 1, Adam at 0.01), ``steps`` updates.
    - ``"ppo"``: :func:`~torchagent.finetune.finetune_ppo` for ``steps`` env steps on
      the Gymnasium env ``name`` (its seed drawn from ``rng``), scored every
      ``steps / 4`` env steps.

    Raises:
        ValueError: an unknown method, or ``"gradient"`` for a task without a
            differentiable env.
    """
    seeds = problem.scenario_seeds(rng, state)

    def mean_return(g: Genome) -> float:
        returns = problem.episode_returns(g, seeds)
        return float(returns.mean()) if np.isfinite(returns).all() else -math.inf

    out: list[Genome] = []
    if method == "gradient":
        if problem.differentiable_env is None:
            raise ValueError(
                f"{problem.name}: lamarck_method 'gradient' needs a differentiable env "
                f"(Pendulum-v1, MountainCarContinuous-v0); use 'ppo'"
            )

        env = problem.differentiable_env(len(seeds))
        for g in genomes:
            result = finetune_control(
                g,
                env,
                seeds=seeds,
                horizon=problem.max_steps or int(getattr(env, "max_episode_steps", 1000)),
                steps=steps,
                lr=0.01,
                gamma=1.0,
                clip=1.0,
                scale_observations=problem.scale_observations,
                score=mean_return,
                score_every=1,
            )
            out.append(result.genome)
        return out
    if method == "ppo":
        from torchagent.finetune.ppo import finetune_ppo

        for g in genomes:
            envs = min(8, max(1, steps // 64))
            rollout = max(8, min(2048, steps // envs))  # SB3's 2 048 unless the budget is less
            result = finetune_ppo(
                g,
                problem.name,
                env_kwargs=dict(problem.env_kwargs or {}),
                timesteps=steps,
                n_envs=envs,
                ppo={"n_steps": rollout, "batch_size": min(64, rollout * envs)},
                seed=int(rng.integers(2**31 - 1)),
                scale_observations=problem.scale_observations,
                score=mean_return,
                score_every=max(1, steps // 4),
                eval_dtype=problem.dtype,
                eval_backend=problem.backend,
            )
            out.append(result.genome)
        return out
    raise ValueError(f"lamarck_method must be 'gradient' or 'ppo', got {method!r}")
