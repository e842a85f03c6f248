"""Evaluating a whole population on episodic control tasks (paper section IV.A.1).

A population is compiled into one :class:`~torchagent.nn.population.PopulationNet` and
played on one batch of environments (B = genomes x scenarios of the round); nothing loops
over genomes in Python. The pieces:

* :class:`ActionMap`: network outputs in [0, 1] to actions (argmax for ``Discrete``,
  ``low + y (high - low)`` for ``Box``).
* :class:`ObservationScaler`: observations to [-1, 1] on every dimension whose bounds are
  finite (the others pass unchanged).
* :func:`rollout`: one episode per row, no auto-reset, finished rows masked out, env steps
  and episodes counted exactly.
* :class:`EpisodicProblem`: the :class:`~torchagent.evolution.Problem` of a batched env,
  with the progressive multi-scenario fitness of Eq. 13.

The batched environment is anything with the interface of
``problems.classic_control.make_batched`` (see :class:`BatchedEnv`); this module knows
no particular task.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch
from gymnasium import spaces

from torchagent._jit import jit
from torchagent.genome import Genome
from torchagent.nn.population import PopulationNet
from torchagent.problem import BatchedEnv, EnvFactory, Evaluation

logger = logging.getLogger("torchagent.evaluation")


# ------------------------------------------------------------------ action / observation
class ActionMap:
    """Network outputs in [0, 1] to the actions a Gymnasium space takes.

    ``Discrete(n, start)``: one output per action, the action is ``start + argmax`` (ties
    to the lowest index). ``Box``: one output per action dimension, ``low + y (high - low)``
    (a dimension without two finite bounds gets ``2 y - 1``).

    Raises:
        ValueError: any other space, or a Box of more than one dimension.
    """

    def __init__(self, space: spaces.Space[Any]) -> None:
        self.space = space
        if isinstance(space, spaces.Discrete):
            self.kind = "discrete"
            self.n_outputs = int(space.n)
            self.start = int(space.start)
        elif isinstance(space, spaces.Box):
            if len(space.shape) != 1:
                raise ValueError(f"only 1-D Box action spaces are supported, got {space}")
            self.kind = "box"
            self.n_outputs = int(space.shape[0])
            low = np.asarray(space.low, dtype=np.float64)
            high = np.asarray(space.high, dtype=np.float64)
            both = np.isfinite(low) & np.isfinite(high)
            self.offset = np.where(both, low, -1.0)
            self.scale = np.where(both, high - low, 2.0)
            self.dtype = space.dtype
        else:
            raise ValueError(
                f"action space {space} is neither Discrete nor Box; torchagent cannot map "
                "network outputs to it"
            )

    def __call__(self, y: np.ndarray) -> np.ndarray:
        """Actions for outputs ``y`` of shape ``(B, n_outputs)``."""
        if self.kind == "discrete":
            return (np.argmax(y, axis=1) + self.start).astype(np.int64)
        return (self.offset + y * self.scale).astype(self.dtype)


class ObservationScaler:
    """Observations to [-1, 1]: ``2 (x - low) / (high - low) - 1`` on each dimension with
    finite bounds; dimensions with an infinite bound are passed unchanged. With
    ``scale=False`` every dimension is passed unchanged (as float64).

    Raises:
        ValueError: a space that is not a 1-D Box.
    """

    def __init__(self, space: spaces.Space[Any], scale: bool = True) -> None:
        if not isinstance(space, spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"the observation space must be a 1-D Box, got {space}")
        low = np.asarray(space.low, dtype=np.float64)
        high = np.asarray(space.high, dtype=np.float64)
        finite = np.isfinite(low) & np.isfinite(high) & (high > low) & bool(scale)
        self.n_inputs = int(space.shape[0])
        self.scale = np.where(finite, 2.0 / np.where(finite, high - low, 1.0), 1.0)
        self.shift = np.where(finite, -low * self.scale - 1.0, 0.0)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(obs, dtype=np.float64) * self.scale + self.shift


# ----------------------------------------------------------------------------- rollout
@dataclass
class Rollout:
    """What :func:`rollout` measured.

    Attributes:
        returns: ``(B,)`` the undiscounted return of every row's episode.
        steps: ``(B,)`` the steps every row's episode took.
    """

    returns: np.ndarray
    steps: np.ndarray

    @property
    def env_steps(self) -> int:
        return int(self.steps.sum())


def rollout(
    net: PopulationNet,
    env: BatchedEnv,
    seeds: Sequence[int],
    actions: ActionMap,
    observations: ObservationScaler,
    max_steps: int | None = None,
    name: str = "env",
    compact: bool = True,
) -> Rollout:
    """Play one episode on every row: row ``b`` is genome ``b // E`` of ``net`` on copy
    ``b`` of ``env``, reset with ``seeds[b]``.

    The environment does not auto-reset; a row whose episode ended (terminated or
    truncated) stops counting (its later rewards and steps are masked; the env may go on
    stepping it). The loop ends when every row has ended, or after ``max_steps`` steps.
    A row that meets a NaN or infinite observation or reward ends there with return
    -inf (the worst fitness), and a warning naming ``name`` and the seed is logged; the
    other rows go on.

    Compaction (``compact``, the default): once at most three quarters of the genomes
    still computed have a live row, the others are dropped. The net then steps only the
    genomes with a live row (``PopulationNet(..., genomes=)``), and an env with a
    ``keep(rows)`` method (the classic-control envs have one) keeps only their copies;
    an env without one goes on receiving actions for every copy (the last ones for the
    dropped copies, whose episodes have ended). The returns and step counts are the same
    either way; only the work done for rows whose episode is over is saved.

    Raises:
        ValueError: the sizes of ``net``, ``env`` and ``seeds`` disagree.
    """
    b = net.batch_size
    if env.num_envs != b or len(seeds) != b:
        raise ValueError(
            f"the net has {b} rows, the env {env.num_envs} copies and {len(seeds)} seeds"
        )
    n_gen, e = net.n_genomes, net.envs_per_genome
    can_keep = compact and callable(getattr(env, "keep", None))
    obs = np.asarray(env.reset(seed=list(seeds)), dtype=np.float64)
    net.reset_state()
    returns = np.zeros(b)
    steps = np.zeros(b, dtype=np.int64)
    alive = np.ones(b, dtype=bool)
    failed = np.zeros(b, dtype=bool)
    genomes = np.arange(n_gen)  # the genomes the net steps
    held = np.arange(b)  # the rows the env holds, in its order (obs, rewards, flags)
    pos: np.ndarray | None = None  # where the net's rows sit in ``held``; None: all of them
    last: np.ndarray | None = None  # the last actions of every held row
    ended = False  # whether some episode ended at the last step (compaction looks then)
    account = jit(_account) or _account  # compiled: one call, not a dozen numpy ops
    t = 0
    with torch.no_grad():
        while True:
            if not np.isfinite(obs).all():  # rare: the row-wise check only then
                bad = np.zeros(b, dtype=bool)
                bad[held] = ~np.isfinite(obs).all(axis=1)
                bad &= alive
                if bad.any():
                    _fail(bad, failed, alive, returns, seeds, name, t, "observation")
                    ended = True
                obs = np.where(np.isfinite(obs), obs, 0.0)  # keep NaN out of the net
            if not alive.any() or (max_steps is not None and t >= max_steps):
                break
            if compact and ended:
                live = np.flatnonzero(alive.reshape(n_gen, e).any(axis=1))
                if 4 * live.size <= 3 * genomes.size:
                    genomes = live
                    rows = (genomes[:, None] * e + np.arange(e)).ravel()
                    at = np.searchsorted(held, rows)
                    if can_keep:
                        env.keep(at)  # type: ignore[attr-defined]
                        obs, held, pos = obs[at], rows, None
                    else:
                        pos = at
                        assert last is not None
                        last = np.array(last, copy=True)
            x = obs if pos is None else obs[pos]
            y = net(observations(x), genomes=None if genomes.size == n_gen else genomes)
            act = actions(y)
            if pos is None:
                last = act
            else:
                assert last is not None
                last[pos] = act
                act = last
            obs, reward, terminated, truncated = env.step(act)
            obs = np.asarray(obs, dtype=np.float64)
            reward = np.asarray(reward, dtype=np.float64)
            done = (np.asarray(terminated, np.bool_), np.asarray(truncated, np.bool_))
            ended, bad_reward = account(held, alive, steps, returns, reward, *done)
            if bad_reward:  # rare: the step that gave it counts, its return is lost
                bad = np.zeros(b, dtype=bool)
                bad[held] = ~np.isfinite(reward)
                bad &= alive
                _fail(bad, failed, alive, returns, seeds, name, t, "reward")
                ended = True
            t += 1
    returns[failed] = -np.inf
    return Rollout(returns, steps)


def _account(
    held: np.ndarray,
    alive: np.ndarray,
    steps: np.ndarray,
    returns: np.ndarray,
    reward: np.ndarray,
    terminated: np.ndarray,
    truncated: np.ndarray,
) -> tuple[bool, bool]:
    """One step's bookkeeping, in place: for each live row ``held[j]``, count the step, add
    ``reward[j]`` and end the row if the step terminated or truncated it. A non-finite
    reward is neither added nor ends the row: the caller fails it (:func:`_fail`).

    Returns:
        (whether some row ended, whether some live row got a non-finite reward).
    """
    ended = False
    bad = False
    for j in range(held.shape[0]):
        r = held[j]
        if not alive[r]:
            continue
        steps[r] += 1
        x = reward[j]
        if not math.isfinite(x):
            bad = True
            continue
        returns[r] += x
        if terminated[j] or truncated[j]:
            alive[r] = False
            ended = True
    return ended, bad


def _fail(
    bad: np.ndarray,
    failed: np.ndarray,
    alive: np.ndarray,
    returns: np.ndarray,
    seeds: Sequence[int],
    name: str,
    t: int,
    what: str,
) -> None:
    for b in np.flatnonzero(bad):
        logger.warning(
            "%s (seed %d) gave a non-finite %s at step %d; that genome gets the worst fitness",
            name,
            seeds[int(b)],
            what,
            t,
        )
    failed |= bad
    alive &= ~bad
    returns[bad] = 0.0


# ------------------------------------------------------------------ progressive fitness
def progressive_fitness(rewards: np.ndarray, played: np.ndarray, n_scenarios: int) -> np.ndarray:
    """Eq. 13 with a floor that keeps early stopping from paying.

    ``F = (sum of the played scenarios' rewards + (N_s - N_p) min(0, worst played)) / N_s``:
    a skipped scenario counts 0 (Eq. 13 as written) unless the genome's worst played reward
    is negative, when it counts that. Eq. 13 taken literally would let a genome with
    negative rewards score better by being stopped earlier; with the floor, stopping never
    scores above playing every skipped scenario at the genome's worst played score.

    Args:
        rewards: ``(G, N_s)`` rewards, read where ``played``.
        played: ``(G, N_s)`` which scenarios each genome played (at least the first).
        n_scenarios: N_s.

    Returns:
        ``(G,)`` fitness.
    """
    r = np.where(played, rewards, 0.0)
    worst = np.where(played, rewards, np.inf).min(axis=1)
    skipped = n_scenarios - played.sum(axis=1)
    with np.errstate(invalid="ignore"):  # 0 skipped x -inf worst is masked out below
        floor = np.where(skipped > 0, skipped * np.minimum(0.0, worst), 0.0)
    return (r.sum(axis=1) + floor) / n_scenarios


def passes(rewards: np.ndarray, best: float, ratio: float = 0.8) -> np.ndarray:
    """Whether each reward earns the next scenario (section IV.A.1): at least ``ratio F*``
    when ``F* >= 0``, at least ``F* / ratio`` when ``F* < 0`` (1.25 F* for 0.8)."""
    threshold = ratio * best if best >= 0 else best / ratio
    return np.asarray(rewards) >= threshold


class EpisodicProblem:
    """A batched episodic task as an AGENT :class:`~torchagent.evolution.Problem`, with
    the progressive multi-scenario fitness of Eq. 13.

    ``scenarios`` (N_s) reset seeds are drawn once per run from the run's generator and kept
    in the run's problem state (so in every checkpoint). Progressive mode: every genome
    plays scenario 1; after scenario j a genome goes on to scenario j + 1 only if its reward
    passes :func:`passes` against F*_j, the best reward any genome has reached on scenario j
    so far in the run (this round included); each round (one scenario, every genome still
    in) runs as one batch. Full mode (``progressive=False``) plays every scenario, all in
    one batch. Fitness: :func:`progressive_fitness`.

    Args:
        make_env: builds a batched env of a given number of copies.
        observation_space, action_space: the single env's spaces.
        scenarios: N_s >= 1.
        progressive: progressive (True) or full evaluation.
        threshold: the pass ratio (0.8 in the paper).
        backend, dtype, threads: the PopulationNet settings (``"auto"``: numba on CPU).
        device: where the networks run (None: the CPU); a CUDA device uses the torch
            backend, the environments stay where they are (numpy on the CPU).
        max_steps: a cap on episode length (None: the env's own time limit).
        name: for messages and reports.
        progress: show a tqdm bar over the scenario rounds of each evaluation (for long
            ones, such as the Box2D tasks); off by default.
        compact: let :func:`rollout` stop computing genomes whose episodes have all
            ended (the same fitnesses, less work; off only to measure the difference).
        scale_observations: map bounded observations to [-1, 1]
            (:class:`ObservationScaler`); False feeds them raw.

    Raises:
        ValueError: bad spaces or settings.
    """

    def __init__(
        self,
        make_env: EnvFactory,
        observation_space: spaces.Space[Any],
        action_space: spaces.Space[Any],
        *,
        scenarios: int = 5,
        progressive: bool = True,
        threshold: float = 0.8,
        backend: Literal["auto", "torch", "numba"] = "auto",
        dtype: torch.dtype = torch.float32,
        threads: int | None = 1,
        device: torch.device | str | None = None,
        max_steps: int | None = None,
        name: str = "episodic",
        progress: bool = False,
        compact: bool = True,
        scale_observations: bool = True,
    ) -> None:
        if scenarios < 1:
            raise ValueError(f"scenarios must be >= 1, got {scenarios}")
        if not 0 < threshold <= 1:
            raise ValueError(f"threshold must be in (0, 1], got {threshold}")
        self.make_env = make_env
        self.actions = ActionMap(action_space)
        self.observations = ObservationScaler(observation_space, scale_observations)
        self.n_inputs = self.observations.n_inputs
        self.n_outputs = self.actions.n_outputs
        self.scenarios = scenarios
        self.progressive = progressive
        self.threshold = threshold
        self.compact = compact
        self.backend = backend
        self.dtype = dtype
        self.threads = threads
        self.device = None if device is None else torch.device(device)
        if self.device is not None and self.device.type != "cpu" and backend == "numba":
            raise ValueError(f"the numba backend runs on the CPU only, not on {self.device}")
        self.max_steps = max_steps
        self.name = name
        self.progress = progress

    def scenario_seeds(self, rng: np.random.Generator, state: dict[str, Any]) -> list[int]:
        """The run's N_s scenario seeds, drawn from ``rng`` on first use."""
        seeds = state.get("scenario_seeds")
        if seeds is None or len(seeds) != self.scenarios:
            seeds = [int(s) for s in rng.integers(0, 2**31 - 1, self.scenarios)]
            state["scenario_seeds"] = seeds
            state["best_rewards"] = [-math.inf] * self.scenarios
        return list(seeds)

    def _play(self, genomes: Sequence[Genome], seeds: Sequence[int]) -> Rollout:
        """Every genome on every seed: rows genome-major, ``len(seeds)`` rows per genome."""
        e = len(seeds)
        on_cpu = self.device is None or self.device.type == "cpu"
        net = PopulationNet(
            genomes,
            e,
            backend=self.backend if on_cpu else "torch",
            dtype=self.dtype,
            device=self.device,
            threads=self.threads if on_cpu and self.backend != "torch" else None,
        )
        env = self.make_env(len(genomes) * e)
        try:
            return rollout(
                net,
                env,
                list(seeds) * len(genomes),
                self.actions,
                self.observations,
                self.max_steps,
                self.name,
                self.compact,
            )
        finally:
            close = getattr(env, "close", None)
            if close is not None:
                close()

    def episode_returns(self, genome: Genome, seeds: Sequence[int]) -> np.ndarray:
        """The return of ``genome`` on one episode per seed, all in one batch (for testing
        a champion on fresh seeds).

        Returns:
            ``(len(seeds),)`` returns, -inf for an episode that met a non-finite value.
        """
        return self._play([genome], list(seeds)).returns

    def evaluate(
        self, genomes: Sequence[Genome], rng: np.random.Generator, state: dict[str, Any]
    ) -> Evaluation:
        """Fitness of every genome (see the class docstring)."""
        g = len(genomes)
        if g == 0:
            return Evaluation([])
        seeds = self.scenario_seeds(rng, state)
        best = [float(b) for b in state["best_rewards"]]
        rewards = np.zeros((g, self.scenarios))
        played = np.zeros((g, self.scenarios), dtype=bool)
        episodes = env_steps = 0
        if not self.progressive:
            out = self._play(genomes, seeds)
            rewards[:] = out.returns.reshape(g, self.scenarios)
            played[:] = True
            episodes, env_steps = g * self.scenarios, out.env_steps
            best = np.maximum(best, rewards.max(axis=0)).tolist()
        else:
            from tqdm import tqdm

            active = np.arange(g)
            rounds = tqdm(
                range(self.scenarios),
                desc="scenarios",
                unit="round",
                leave=False,
                disable=not self.progress,
            )
            for j in rounds:
                if active.size == 0:
                    break
                out = self._play([genomes[int(i)] for i in active], [seeds[j]])
                rewards[active, j] = out.returns
                played[active, j] = True
                episodes += active.size
                env_steps += out.env_steps
                best[j] = max(best[j], float(out.returns.max()))
                active = active[passes(out.returns, best[j], self.threshold)]
        state["best_rewards"] = best
        fitness = progressive_fitness(rewards, played, self.scenarios)
        return Evaluation(fitness.tolist(), episodes=episodes, env_steps=env_steps)
