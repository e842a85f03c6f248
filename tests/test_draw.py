"""Drawings: the layout's placement rules on a hand-built genome, and a drawing that changes
when a memory type or a weight's sign does."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from torchagent.draw import draw_genome, figure_to_array, genome_layout
from torchagent.genome import Activation, EdgeGene, Genome, NodeGene


def memory_genome(hidden_memory: int = 1, sign: float = 1.0) -> Genome:
    """2 inputs, bias, 2 outputs, three hidden nodes (two with memory), a skip edge."""
    nodes = [
        NodeGene(0, "input"),
        NodeGene(1, "input"),
        NodeGene(2, "bias"),
        NodeGene(3, "output", Activation.MOD_SIGMOID, 0),
        NodeGene(4, "output", Activation.SIGMOID, 1),
        NodeGene(5, "hidden", Activation.RAMP, hidden_memory),
        NodeGene(6, "hidden", Activation.SIGMOID, 2),
        NodeGene(7, "hidden", Activation.MOD_SIGMOID, 0),
    ]
    weights = [
        (0, 5, 1.2),
        (1, 5, -0.7),
        (2, 6, 0.3),
        (5, 6, -1.5 * sign),
        (6, 3, 2.0),
        (0, 3, -0.2),
        (1, 7, 0.9),
        (7, 4, -0.4),
        (5, 4, 0.1),
    ]
    edges = [EdgeGene(s, t, w, i) for i, (s, t, w) in enumerate(weights)]
    return Genome.build(2, 2, nodes, edges, fitness=1.5).validate()


def test_layout_puts_inputs_left_outputs_right_and_edges_forward() -> None:
    g = memory_genome()
    pos = genome_layout(g)
    assert set(pos) == set(g.nodes)
    assert all(pos[n][0] == 0 for n in (0, 1, 2))
    assert [pos[n][1] for n in (0, 1, 2)] == sorted((pos[n][1] for n in (0, 1, 2)), reverse=True)
    last = max(x for x, _ in pos.values())
    assert all(pos[n][0] == last for n in g.output_ids)
    assert all(pos[e.source][0] < pos[e.target][0] for e in g.edges.values())
    assert pos[6][0] == 2  # after hidden node 5, its deepest predecessor
    assert len(set(pos.values())) == len(pos)  # no two nodes on one spot


def test_draw_genome_writes_a_png_that_shows_memory_and_weight_sign(tmp_path: Path) -> None:
    path = tmp_path / "champion.png"
    fig = draw_genome(memory_genome(), path)
    assert isinstance(fig, Figure)
    assert path.read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    base = figure_to_array(fig)
    assert base.dtype == np.uint8 and base.ndim == 3 and base.shape[2] == 3
    assert np.array_equal(base, figure_to_array(draw_genome(memory_genome())))  # deterministic
    assert not np.array_equal(base, figure_to_array(draw_genome(memory_genome(hidden_memory=0))))
    assert not np.array_equal(base, figure_to_array(draw_genome(memory_genome(sign=-1.0))))
