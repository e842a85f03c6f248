"""Gymnasium control tasks as AGENT problems, evaluated as one batch per round.

The classic-control tasks run on the bit-exact numpy re-implementations of
:mod:`problems.classic_control`; everything else goes through :mod:`problems.gym_envs`
(``gymnasium.vector``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from problems import classic_control
from torchagent.evaluation import EpisodicProblem


def make_problem(
    env_id: str,
    *,
    scenarios: int = 5,
    progressive: bool = True,
    threshold: float = 0.8,
    env_kwargs: Mapping[str, Any] | None = None,
    **kwargs: Any,
) -> EpisodicProblem:
    """The problem of Gymnasium env ``env_id``.

    Args:
        env_id: a Gymnasium id (Box observation; Discrete or Box action).
        scenarios: N_s, the scenarios per evaluation (Eq. 13).
        progressive: progressive (True) or full evaluation.
        threshold: the pass ratio of the progressive evaluation.
        env_kwargs: keyword arguments for ``gymnasium.make`` (Gymnasium-vector envs only).
        kwargs: passed to :class:`~torchagent.evaluation.EpisodicProblem` (backend, ...).

    Raises:
        ValueError: an unknown env id or unsupported spaces.
    """
    probe: Any
    if env_id in classic_control.KNOWN_ENV_IDS and not env_kwargs:
        probe = classic_control.make_batched(env_id, 1)

        def make_env(n: int) -> Any:
            return classic_control.make_batched(env_id, n)

    else:
        from problems import gym_envs

        probe = gym_envs.make_vector(env_id, 1, asynchronous=False, env_kwargs=env_kwargs)
        probe.close()

        def make_env(n: int) -> Any:
            return gym_envs.make_vector(env_id, n, env_kwargs=env_kwargs)

    return EpisodicProblem(
        make_env,
        probe.observation_space,
        probe.action_space,
        scenarios=scenarios,
        progressive=progressive,
        threshold=threshold,
        name=env_id,
        **kwargs,
    )
