"""describe / summary: a genome's figures, checked on a hand-built genome whose counts, degrees
and depths are worked out by hand, and for consistency on random and evolved genomes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from torchagent.complexity import genome_complexity
from torchagent.genome import Activation, EdgeGene, Genome, NodeGene
from torchagent.inspection import describe, summary
from torchagent.nn import compile_genome
from torchagent.reference import random_genome

A = Activation

# 2 inputs (0, 1), bias 2, outputs 3 and 4 (4 without edges), hidden 5, 6, 7:
#   0 -> 5 -> 6 -> 3,  1 -> 5,  2 -> 7 -> 3,  0 -> 3 (a skip connection)
# Depths: 5 and 7 are 1, 6 is 2, 3 is 3 (fed by 6), 4 is 0: three layers.
EDGES = [(0, 5), (1, 5), (5, 6), (6, 3), (2, 7), (7, 3), (0, 3)]
WEIGHTS = [-1.25, -0.75, -0.25, 0.25, 0.75, 1.25, 1.75]
# Innovation numbers out of edge order, with gaps.
INNOVATIONS = [9, 2, 14, 3, 7, 30, 1]
# id: (kind, activation, memory, in-degree, out-degree, depth)
NODES = {
    0: ("input", None, None, 0, 2, 0),
    1: ("input", None, None, 0, 1, 0),
    2: ("bias", None, None, 0, 1, 0),
    3: ("output", "mod_sigmoid", 0, 3, 0, 3),
    4: ("output", "ramp", 1, 0, 0, 0),
    5: ("hidden", "sigmoid", 2, 2, 1, 1),
    6: ("hidden", "ramp", 1, 1, 1, 2),
    7: ("hidden", "mod_sigmoid", 0, 1, 1, 1),
}


def hand_genome(fitness: float | None = -71.25) -> Genome:
    nodes = []
    for nid, (kind, act, mem, *_) in NODES.items():
        if act is None:
            nodes.append(NodeGene(nid, kind))  # type: ignore[arg-type]
        else:
            nodes.append(NodeGene(nid, kind, Activation.parse(act), mem))  # type: ignore[arg-type]
    edges = [EdgeGene(s, t, w, i) for (s, t), w, i in zip(EDGES, WEIGHTS, INNOVATIONS, strict=True)]
    return Genome.build(2, 2, nodes, edges, fitness).validate()


def hand_complexity() -> float:
    # Eq. 12 with the degrees of NODES: sum over edges of 1 / (d_out(u) d_in(v)).
    terms = [1 / (2 * 2), 1 / (1 * 2), 1 / (1 * 1), 1 / (1 * 3), 1 / (1 * 1), 1 / (1 * 3)]
    terms.append(1 / (2 * 3))
    n = 8
    return 1 - 1 / n - sum(terms) / n**2


def test_summary_of_the_hand_built_genome() -> None:
    s = summary(hand_genome())
    assert s["n_inputs"] == 2 and s["n_outputs"] == 2
    assert s["fitness"] == -71.25
    assert s["n_nodes"] == 8
    assert s["nodes_by_kind"] == {"input": 2, "bias": 1, "output": 2, "hidden": 3}
    assert s["activations"] == {"mod_sigmoid": 2, "ramp": 2, "sigmoid": 1}
    assert s["memory"] == {0: 2, 1: 2, 2: 1}
    assert s["n_edges"] == 7
    assert s["depth"] == 3
    assert s["complexity"] == pytest.approx(hand_complexity(), abs=1e-15)
    assert s["nodes"] == [
        {
            "id": nid,
            "kind": kind,
            "activation": act,
            "memory": mem,
            "in_degree": din,
            "out_degree": dout,
            "depth": depth,
        }
        for nid, (kind, act, mem, din, dout, depth) in NODES.items()
    ]
    by_innovation = sorted(zip(INNOVATIONS, EDGES, WEIGHTS, strict=True))
    assert s["edges"] == [
        {"innovation": i, "source": src, "target": tgt, "weight": w}
        for i, (src, tgt), w in by_innovation
    ]
    json.dumps(s)  # plain data


def test_describe_of_the_hand_built_genome() -> None:
    text = describe(hand_genome())
    lines = text.splitlines()
    assert text.endswith("\n")
    assert lines[0] == "genome: 2 inputs, 2 outputs, fitness -71.25"
    assert "nodes: 8 (input 2, bias 1, output 2, hidden 3)" in lines
    assert "activations: mod_sigmoid 2, ramp 2, sigmoid 1" in lines
    assert "memory: M=0 2, M=1 2, M=2 1" in lines
    assert "edges: 7" in lines
    assert "depth: 3" in lines
    assert f"complexity (Eq. 12): {hand_complexity():.6f}" in lines

    start = lines.index("nodes:")
    assert lines[start + 1].split() == ["id", "kind", "activation", "memory", "in", "out", "depth"]
    rows = [line.split() for line in lines[start + 2 : start + 2 + len(NODES)]]
    expected_rows = [
        [str(nid), kind, act or "-", "-" if mem is None else str(mem)]
        + [str(din), str(dout), str(depth)]
        for nid, (kind, act, mem, din, dout, depth) in NODES.items()
    ]
    assert rows == expected_rows
    assert lines[start + 2 + len(NODES)] == ""

    start = lines.index("edges:")
    assert lines[start + 1].split() == ["innovation", "source", "target", "weight"]
    rows = [line.split() for line in lines[start + 2 :]]
    assert rows == [
        [str(i), str(src), str(tgt), str(w)]
        for i, (src, tgt), w in sorted(zip(INNOVATIONS, EDGES, WEIGHTS, strict=True))
    ]


def test_describe_unevaluated_genome_without_edges() -> None:
    nodes = [NodeGene(0, "input"), NodeGene(1, "bias"), NodeGene(2, "output", A.SIGMOID, 2)]
    genome = Genome.build(1, 1, nodes, []).validate()
    s = summary(genome)
    assert s["depth"] == 0 and s["n_edges"] == 0 and s["edges"] == []
    assert s["activations"] == {"mod_sigmoid": 0, "ramp": 0, "sigmoid": 1}
    assert s["memory"] == {0: 0, 1: 0, 2: 1}
    assert s["complexity"] == pytest.approx(1 - 1 / 3)
    text = describe(genome)
    assert "fitness not evaluated" in text.splitlines()[0]
    assert text.splitlines()[-1].split() == ["innovation", "source", "target", "weight"]


def test_figures_agree_on_random_genomes() -> None:
    rng = np.random.default_rng(0)
    for _ in range(30):
        genome = random_genome(
            rng, int(rng.integers(1, 6)), int(rng.integers(1, 4)), int(rng.integers(0, 14))
        )
        s = summary(genome)
        assert sum(s["nodes_by_kind"].values()) == s["n_nodes"] == len(genome.nodes)
        noninput = s["nodes_by_kind"]["output"] + s["nodes_by_kind"]["hidden"]
        assert sum(s["activations"].values()) == sum(s["memory"].values()) == noninput
        assert sum(n["in_degree"] for n in s["nodes"]) == s["n_edges"] == len(genome.edges)
        assert sum(n["out_degree"] for n in s["nodes"]) == s["n_edges"]
        assert s["depth"] == compile_genome(genome).n_layers
        assert s["complexity"] == genome_complexity(genome)
        depth = {n["id"]: n["depth"] for n in s["nodes"]}
        for e in s["edges"]:
            assert depth[e["target"]] > depth[e["source"]]
        text = describe(genome)
        assert len(text.splitlines()) == 9 + 1 + len(genome.nodes) + 3 + len(genome.edges)


def test_bad_genomes_are_refused() -> None:
    with pytest.raises(TypeError, match="Genome"):
        summary(hand_genome().to_dict())  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="Genome"):
        describe("genome.json")  # type: ignore[arg-type]
    good = hand_genome()
    cyclic = Genome.build(
        2, 2, good.nodes.values(), [*good.edges.values(), EdgeGene(6, 5, 0.5, 99)]
    )
    with pytest.raises(ValueError, match="cycle"):
        summary(cyclic)
    with pytest.raises(ValueError, match="cycle"):
        describe(cyclic)
