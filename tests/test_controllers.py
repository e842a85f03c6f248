"""Selection (II.D), the two controllers (III, Eq. 6-11) and complexity (Eq. 12).

Every expected value is worked out by hand from the paper's equations (the arithmetic is
in the comments), never copied from the code's output.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from torchagent import adaptation, complexity, selection
from torchagent.config import CONTROLLED_RATES, AgentConfig
from torchagent.evolution import Agent
from torchagent.genome import Activation, EdgeGene, Genome, NodeGene

# ------------------------------------------------------------------- Eq. 6 and Eq. 7


def test_diversity_is_the_mst_length_of_a_known_graph() -> None:
    # Three count vectors (15 columns: 3 node counts, 12 edge counts), alpha_P = alpha_E = 0.5.
    v0 = [0] * 15
    v1 = [2] + [0] * 14  # two more mod_sigmoid nodes than v0
    v2 = [2, 0, 0, 4] + [0] * 11  # as v1, plus four edges of type (input -> mod_sigmoid)
    # d01 = 0.5 * 2 = 1, d12 = 0.5 * 4 = 2, d02 = 0.5 * 2 + 0.5 * 4 = 3.
    # The MST keeps the two shortest edges (1 + 2), the longest one closes a cycle.
    assert adaptation.diversity([v0, v1, v2]) == pytest.approx(3.0)
    # With alpha_P = 1, alpha_E = 0.25: d01 = 2, d12 = 1, d02 = 3 -> MST = 3 again, but
    # a fourth vector at node distance 1 from v0 adds an edge of length 1.
    v3 = [1] + [0] * 14
    # d30 = 1, d31 = 1, d32 = 1 + 1 = 2: v3 joins at cost 1 and replaces d01 (2) by d31 (1):
    # tree {v0-v3: 1, v3-v1: 1, v1-v2: 1} = 3.
    assert adaptation.diversity([v0, v1, v2, v3], alpha_p=1.0, alpha_e=0.25) == pytest.approx(3.0)
    # Copies are at distance 0 and do not change the length.
    assert adaptation.diversity([v0, v0, v1, v2, v2]) == pytest.approx(3.0)
    assert adaptation.diversity([v0]) == 0.0


def test_desired_diversity_decays_linearly() -> None:
    # Eq. 7: D_d,t = D_0 (beta t_max - t) / (beta t_max).
    assert adaptation.desired_diversity(100.0, 0, 50) == pytest.approx(100.0)
    assert adaptation.desired_diversity(100.0, 25, 50) == pytest.approx(50.0)
    assert adaptation.desired_diversity(100.0, 50, 50) == pytest.approx(0.0)
    # beta = 2: 100 * (100 - 50) / 100 = 50 at the last generation.
    assert adaptation.desired_diversity(100.0, 50, 50, beta_d=2.0) == pytest.approx(50.0)
    # Past beta t_max the target is held at 0, not negative.
    assert adaptation.desired_diversity(100.0, 60, 50) == 0.0
    with pytest.raises(ValueError, match="t_max"):
        adaptation.desired_diversity(1.0, 0, 0)


# ---------------------------------------------------------------------------- Eq. 9


def test_eq9_raises_the_ratio_when_diversity_is_below_target() -> None:
    # Normalised by D_0 = 100: diff = (10 - 20) / 100 = -0.1; ratio 0.4 e^{0.1 * 0.1}.
    up = adaptation.update_tournament_ratio(0.4, 10.0, 20.0, 0.1, normalise_by=100.0)
    assert up == pytest.approx(0.4 * math.exp(0.01))
    assert up > 0.4
    # Above target: diff = +0.1 -> 0.4 e^{-0.01}, lower.
    down = adaptation.update_tournament_ratio(0.4, 30.0, 20.0, 0.1, normalise_by=100.0)
    assert down == pytest.approx(0.4 * math.exp(-0.01))
    # Literal Eq. 9 (no normalisation): 0.4 e^{-0.1 * (10 - 20)} = 0.4 e = 1.087 -> clamp 0.6.
    assert adaptation.update_tournament_ratio(0.4, 10.0, 20.0, 0.1) == 0.6
    # and 0.4 e^{-0.1 * 30} = 0.0199 -> clamped to the lower bound 0.1.
    assert adaptation.update_tournament_ratio(0.4, 50.0, 20.0, 0.1) == 0.1
    # K_D = 0 switches the controller off.
    assert adaptation.update_tournament_ratio(0.4, 10.0, 20.0, 0.0) == pytest.approx(0.4)
    # A huge difference saturates instead of overflowing.
    assert adaptation.update_tournament_ratio(0.4, -1e9, 0.0, 0.1) == 0.6


def test_tournament_pair_is_the_closest_fraction() -> None:
    # 0.4 = 2/5 = 4/10; without a current pair the smaller tournament wins.
    assert adaptation.tournament_pair(0.4) == (5, 2)
    # With N_T = 10 in use, 4/10 is as close and nearer the current pair.
    assert adaptation.tournament_pair(0.4, current=(10, 3)) == (10, 4)
    assert adaptation.tournament_pair(0.1) == (10, 1)
    assert adaptation.tournament_pair(0.6) == (5, 3)
    # 0.34: 1/3 = 2/6 = 3/9 (error 0.0067) beat 3/8 (0.035) and 3/10 (0.04); from N_T = 8
    # the nearest of 3, 6, 9 is 9.
    assert adaptation.tournament_pair(0.34, current=(8, 3)) == (9, 3)
    # max_entrants bounds N_T: at most 5 entrants, 0.1 is best realised by 1/5.
    assert adaptation.tournament_pair(0.1, max_entrants=5) == (5, 1)


# --------------------------------------------------------------------------- Eq. 10


def test_improvement_metric_on_short_histories() -> None:
    # f = 1, 2, 4 (t = 2), alpha 1.1: i = 0: (1.1 * 3)^0 = 1; i = 1: (1.1 * 2)^(1/2) = 1.48324.
    assert adaptation.improvement_metric([1.0, 2.0, 4.0], 1.1) == pytest.approx(
        1.0 + math.sqrt(2.2)
    )
    # f = 0, 1, 1, 2 (t = 3), alpha 1: 2^0 + 1^(1/3) + 1^(2/3) = 3.
    assert adaptation.improvement_metric([0.0, 1.0, 1.0, 2.0], 1.0) == pytest.approx(3.0)
    # f = 0, 4, 2 (t = 2), alpha 1: i = 0: 2^0 = 1; i = 1: 2 - 4 < 0 counts as 0.
    assert adaptation.improvement_metric([0.0, 4.0, 2.0], 1.0) == pytest.approx(1.0)
    # Only decline, or no change at all: no improvement.
    assert adaptation.improvement_metric([3.0, 2.0, 1.0]) == 0.0
    assert adaptation.improvement_metric([5.0, 5.0, 5.0]) == 0.0
    assert adaptation.improvement_metric([5.0]) == 0.0
    # A generation where every evaluation failed (-inf) contributes nothing:
    # f = -inf, 1, 2, alpha 1.5: i = 0 -> 0; i = 1: (1.5 * 1)^(1/2).
    assert adaptation.improvement_metric([-math.inf, 1.0, 2.0], 1.5) == pytest.approx(1.5**0.5)


# --------------------------------------------------------------------------- Eq. 11

BOUNDS = {"weight": (0.01, 0.2), "add_node": (0.002, 0.05)}


def test_eq11_lowers_rates_when_the_best_improves_faster() -> None:
    # I_be = 2 > I_av = 1: mu e^{-0.1 (2 - 1) / 2} = mu e^{-0.05}.
    out = adaptation.update_mutation_rates({"weight": 0.1, "add_node": 0.01}, 2.0, 1.0, 0.1, BOUNDS)
    assert out["weight"] == pytest.approx(0.1 * math.exp(-0.05)) and out["weight"] < 0.1
    assert out["add_node"] == pytest.approx(0.01 * math.exp(-0.05))


def test_eq11_raises_rates_when_the_average_catches_up() -> None:
    # I_be = 1 < I_av = 2: mu e^{-0.1 (1 - 2) / 1} = mu e^{0.1}.
    out = adaptation.update_mutation_rates({"weight": 0.1}, 1.0, 2.0, 0.1, BOUNDS)
    assert out["weight"] == pytest.approx(0.1 * math.exp(0.1)) and out["weight"] > 0.1
    # Clamped at the upper bound.
    assert adaptation.update_mutation_rates({"weight": 0.2}, 1.0, 2.0, 0.1, BOUNDS) == {
        "weight": 0.2
    }


def test_eq11_clip_bounds_the_step_of_a_stalled_best() -> None:
    # I_be = 0.01, I_av = 5: the literal exponent is -0.1 (0.01 - 5) / 0.01 = 49.9, which
    # pins the rate to its bound; clipped to 1 the rate grows by e^{0.1} only.
    literal = adaptation.update_mutation_rates({"weight": 0.1}, 0.01, 5.0, 0.1, BOUNDS)
    assert literal["weight"] == 0.2
    clipped = adaptation.update_mutation_rates({"weight": 0.1}, 0.01, 5.0, 0.1, BOUNDS, clip=1.0)
    assert clipped["weight"] == pytest.approx(0.1 * math.exp(0.1))


def test_eq11_leaves_rates_alone_without_improvement_or_gain() -> None:
    rates = {"weight": 0.1, "add_node": 0.01}
    assert adaptation.update_mutation_rates(rates, 0.0, 3.0, 0.1, BOUNDS) == rates
    assert adaptation.update_mutation_rates(rates, 2.0, 1.0, 0.0, BOUNDS) == rates


# ----------------------------------------------------------------------- selection


def test_tournaments_never_pick_genomes_that_cannot_win() -> None:
    # m = 10, N_T = 5, N_W = 2: a genome of rank k (1 = best) is among a tournament's top 2
    # only if at most one of the other four entrants is better, i.e. at least three of them
    # are worse; 10 - k genomes are worse than rank k, so k <= 7 is needed and ranks 8, 9
    # and 10 (indices 7, 8, 9) can never be picked.
    fitness = np.arange(10, 0, -1, dtype=float)  # index i has rank i + 1
    rng = np.random.default_rng(0)
    pairs = selection.tournament_select(fitness, 5, 2, 500, rng)
    assert pairs.shape == (500, 2)
    picked = set(np.unique(pairs).tolist())
    assert picked.isdisjoint({7, 8, 9})
    assert {0, 1, 2, 3, 4} <= picked


def test_whole_niche_tournaments_always_pick_the_best() -> None:
    fitness = [0.3, 2.0, -1.0, 1.5]
    pairs = selection.tournament_select(fitness, 6, 1, 20, np.random.default_rng(1))
    assert (pairs == 1).all()


def test_selection_pressure_follows_the_ratio() -> None:
    # The best of m = 20 enters a tournament of N_T distinct entrants with probability
    # N_T / m and then always wins; each tournament sends N_W genomes to the pool, so the
    # best fills a share (N_T / m) / N_W of the pool: 0.25 for (5, 1), 0.125 for (5, 2).
    fitness = np.linspace(0.0, 1.0, 20)
    rng = np.random.default_rng(2)
    for n_w, expected in [(1, 0.25), (2, 0.125)]:
        pairs = selection.tournament_select(fitness, 5, n_w, 20000, rng)
        share = float(np.mean(pairs == 19))
        # 40000 pool slots: the standard error is below 0.003 in both cases.
        assert abs(share - expected) < 0.015, (n_w, share)


def test_single_entrant_tournaments_are_uniform() -> None:
    fitness = np.linspace(0.0, 1.0, 8)
    pairs = selection.tournament_select(fitness, 1, 1, 8000, np.random.default_rng(3))
    counts = np.bincount(pairs.ravel(), minlength=8) / pairs.size
    assert np.all(np.abs(counts - 1 / 8) < 0.02)


def test_nan_fitness_loses_and_selection_is_seeded() -> None:
    fitness = [np.nan, 1.0, 0.5]
    pairs = selection.tournament_select(fitness, 3, 2, 50, np.random.default_rng(4))
    assert 0 not in pairs
    a = selection.tournament_select(np.arange(30.0), 5, 2, 40, np.random.default_rng(9))
    b = selection.tournament_select(np.arange(30.0), 5, 2, 40, np.random.default_rng(9))
    assert np.array_equal(a, b)


def test_selection_rejects_bad_arguments() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="N_W <= N_T"):
        selection.tournament_select([1.0, 2.0], 2, 3, 1, rng)
    with pytest.raises(ValueError, match="empty niche"):
        selection.tournament_select([], 2, 1, 1, rng)
    with pytest.raises(ValueError, match="n_offspring"):
        selection.tournament_select([1.0], 2, 1, -1, rng)
    assert selection.tournament_select([1.0], 2, 1, 0, rng).shape == (0, 2)


# --------------------------------------------------------------------------- Eq. 12


def _genome(n_inputs: int, hidden: list[int], edges: list[tuple[int, int]]) -> Genome:
    nodes = [NodeGene(i, "input") for i in range(n_inputs)]
    nodes.append(NodeGene(n_inputs, "bias"))
    nodes.append(NodeGene(n_inputs + 1, "output", Activation.SIGMOID, 0))
    nodes += [NodeGene(h, "hidden", Activation.RAMP, 0) for h in hidden]
    return Genome.build(
        n_inputs, 1, nodes, [EdgeGene(s, t, 0.5, i) for i, (s, t) in enumerate(edges)]
    )


def test_complexity_on_hand_worked_graphs() -> None:
    # 1 input, bias, output; edge 0 -> 2: n = 3, sum = 1 / (1 * 1) -> S = 1 - 1/3 - 1/9.
    assert complexity.genome_complexity(_genome(1, [], [(0, 2)])) == pytest.approx(5 / 9)
    # Star 0, 1, 2 -> 3 (inputs 0, 1, bias 2, output 3): each edge 1 / (1 * 3), sum 1,
    # n = 4 -> S = 1 - 1/4 - 1/16 = 11/16.
    star = _genome(2, [], [(0, 3), (1, 3), (2, 3)])
    assert complexity.genome_complexity(star) == pytest.approx(11 / 16)
    # Input 0, bias 1, output 2, hidden 3; edges 0->3, 3->2, 0->2. d_out(0) = 2,
    # d_out(3) = 1, d_in(3) = 1, d_in(2) = 2: sum = 1/2 + 1/2 + 1/4 = 1.25, n = 4
    # -> S = 1 - 1/4 - 1.25/16 = 0.671875.
    skip = _genome(1, [3], [(0, 3), (3, 2), (0, 2)])
    assert complexity.genome_complexity(skip) == pytest.approx(0.671875)
    both = complexity.population_complexity([star, skip])
    assert both.tolist() == pytest.approx([11 / 16, 0.671875])


# ----------------------------------------------------------- switches in a real run


def _fitness(genomes: list[Genome]) -> list[float]:
    return [math.tanh(sum(e.weight for e in g.edges.values())) for g in genomes]


def test_zero_gains_switch_the_controllers_off() -> None:
    config = AgentConfig(population_size=30, generations=6, k_d=0.0, k_i=0.0)
    agent = Agent(_fitness, config, seed=0, n_inputs=3, n_outputs=1)
    agent.run(6)
    st = agent.state
    assert st.tournament_ratio == pytest.approx(
        config.tournament_winners / config.tournament_entrants
    )
    assert (st.n_t, st.n_w) == (config.tournament_entrants, config.tournament_winners)
    assert st.rates == pytest.approx(config.initial_rates())


def test_controllers_move_in_a_real_run() -> None:
    config = AgentConfig(population_size=30, generations=6)
    agent = Agent(_fitness, config, seed=0, n_inputs=3, n_outputs=1)
    agent.run(6)
    st = agent.state
    assert st.rates != pytest.approx(config.initial_rates())
    for name in CONTROLLED_RATES:
        lo, hi = config.rate_bounds()[name]
        assert lo <= st.rates[name] <= hi
