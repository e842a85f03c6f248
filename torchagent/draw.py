"""Drawings of a genome's topology with matplotlib (the Agg canvas, without pyplot, so a
figure is freed with its last reference and nothing needs a display).

* :func:`genome_layout`: where each node goes (inputs left, outputs right, edges pointing
  right).
* :func:`draw_genome`: the drawing itself, with a legend for activations, memory and weight
  signs.
* :func:`figure_to_array`: a figure rendered to an RGB array (for TensorBoard images).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import FancyArrowPatch

from torchagent import graph
from torchagent.genome import Activation, Genome

__all__ = ["draw_genome", "figure_to_array", "genome_layout"]

_INPUT_COLOUR = "#e2e8f0"
_BIAS_COLOUR = "#a0aec0"
_ACTIVATION_COLOURS = {
    Activation.MOD_SIGMOID: "#f6ad55",
    Activation.RAMP: "#68d391",
    Activation.SIGMOID: "#b794f4",
}
_POSITIVE = "#2b6cb0"
_NEGATIVE = "#c53030"
_NODE_PT = 18.0  # node diameter in points; memory rings add 6 points each


def genome_layout(genome: Genome) -> dict[int, tuple[float, float]]:
    """Drawing positions ``(x, y)`` of every node: inputs and bias in column 0 (observation
    order top to bottom, bias last), each hidden node one column right of its deepest
    predecessor, all outputs in the last column (action order); every edge points right.
    Hidden nodes are ordered in their column by the mean height of their predecessors
    (one barycentre pass, which removes most crossings of small networks).
    """
    pairs = [
        (e.source, e.target)
        for e in genome.edges.values()
        if e.source in genome.nodes and e.target in genome.nodes
    ]
    preds: dict[int, list[int]] = {}
    for s, t in pairs:
        preds.setdefault(t, []).append(s)
    column: dict[int, int] = {}
    outputs = set(genome.output_ids)
    for n in graph.topological_order(genome.nodes.keys(), pairs):
        kind = genome.nodes[n].kind
        if kind in ("input", "bias"):
            column[n] = 0
        elif kind == "hidden":
            column[n] = 1 + max((column[p] for p in preds.get(n, ())), default=0)
    last = 1 + max((c for n, c in column.items() if n not in outputs), default=0)
    for n in genome.nodes:
        if n not in column:  # outputs
            column[n] = last
    by_column: dict[int, list[int]] = {}
    for n in sorted(genome.nodes):
        by_column.setdefault(column[n], []).append(n)
    pos: dict[int, tuple[float, float]] = {}
    for c in sorted(by_column):
        members = by_column[c]
        if 0 < c < last:
            members.sort(key=lambda n: (_barycentre(n, preds, pos), n))
        m = len(members)
        for k, n in enumerate(members):
            pos[n] = (float(c), (m - 1) / 2 - k)
    return pos


def _barycentre(
    n: int, preds: Mapping[int, list[int]], pos: Mapping[int, tuple[float, float]]
) -> float:
    ys = [pos[p][1] for p in preds.get(n, ()) if p in pos]
    return -sum(ys) / len(ys) if ys else 0.0  # negated: higher predecessors sort first


def draw_genome(genome: Genome, path: str | os.PathLike[str] | None = None) -> Figure:
    """Draw a genome's topology (see :func:`genome_layout` for the placement).

    Node fill is the activation (Eq. 1): orange ``mod_sigmoid``, green ``ramp``, purple
    ``sigmoid``; inputs light grey, the bias dark grey. Memory (Eq. 2) is a ring around the
    node: one ring for M = 1 (first difference), two for M = 2 (second difference). Edges
    are blue for positive and red for negative weights, their width and opacity growing
    with ``|w|`` (relative to the largest weight of the genome); edges that skip a column
    are curved so they do not run through nodes. A legend explains all of it.

    Args:
        genome: the genome to draw.
        path: where to save the drawing (format from the extension, e.g. ``.png``,
            ``.svg``); None only returns the figure.

    Returns:
        The matplotlib Figure (not registered with pyplot: it is freed with its last
        reference; render it with :func:`figure_to_array` or ``fig.savefig``).
    """
    pos = genome_layout(genome)
    n_columns = 1 + int(max(x for x, _ in pos.values()))
    tallest = max(sum(1 for x, _ in pos.values() if x == c) for c in range(n_columns))
    fig = Figure(
        figsize=(max(4.5, 1.3 * n_columns + 2.6), max(3.0, 0.45 * tallest + 1.4)),
        layout="constrained",
    )
    ax = fig.add_subplot()
    ax.set_axis_off()

    weights = [abs(e.weight) for e in genome.edges.values() if math.isfinite(e.weight)]
    w_max = max(weights, default=1.0) or 1.0
    for e in genome.edges.values():
        if e.source not in pos or e.target not in pos:
            continue
        (x0, y0), (x1, y1) = pos[e.source], pos[e.target]
        strength = min(abs(e.weight) / w_max, 1.0) if math.isfinite(e.weight) else 1.0
        skip = x1 - x0 > 1
        ax.add_patch(
            FancyArrowPatch(
                (x0, y0),
                (x1, y1),
                arrowstyle="-|>",
                mutation_scale=7,
                connectionstyle=f"arc3,rad={0.25 if skip else 0.0}",
                shrinkA=_radius(genome, e.source),
                shrinkB=_radius(genome, e.target),
                color=_POSITIVE if e.weight >= 0 else _NEGATIVE,
                linewidth=0.4 + 2.6 * strength,
                alpha=0.35 + 0.65 * strength,
                zorder=1,
            )
        )

    ids = list(pos)
    xs = np.array([pos[n][0] for n in ids])
    ys = np.array([pos[n][1] for n in ids])
    colours = [_node_colour(genome, n) for n in ids]
    ax.scatter(xs, ys, s=_NODE_PT**2, c=colours, edgecolors="black", linewidths=0.8, zorder=3)
    for m in (1, 2):
        ringed = [i for i, n in enumerate(ids) if genome.nodes[n].memory >= m]
        if ringed:
            ax.scatter(
                xs[ringed],
                ys[ringed],
                s=(_NODE_PT + 6 * m) ** 2,
                facecolors="none",
                edgecolors="black",
                linewidths=0.9,
                zorder=2,
            )
    for n, (x, y) in pos.items():
        ax.text(x, y, str(n), ha="center", va="center", fontsize=6, zorder=4)
        kind = genome.nodes[n].kind
        if kind == "input":
            ax.text(x - 0.18, y, f"x{n}", ha="right", va="center", fontsize=7)
        elif kind == "bias":
            ax.text(x - 0.18, y, "bias", ha="right", va="center", fontsize=7)
        elif kind == "output":
            k = n - genome.output_ids.start
            ax.text(x + 0.18, y, f"y{k}", ha="left", va="center", fontsize=7)
    ax.set_xlim(-0.7, n_columns - 0.3)
    ax.set_ylim(-tallest / 2 - 0.1, tallest / 2 + 0.1)

    def dot(face: str, size: float = 8.0) -> Line2D:
        return Line2D(
            [],
            [],
            marker="o",
            linestyle="",
            markerfacecolor=face,
            markeredgecolor="black",
            markersize=size,
        )

    def ring(size: float) -> Line2D:
        return dot("none", size)

    handles: list[Any] = [
        dot(_INPUT_COLOUR),
        dot(_BIAS_COLOUR),
        *(dot(_ACTIVATION_COLOURS[a]) for a in Activation),
        (dot("white"), ring(11.0)),
        (dot("white"), ring(11.0), ring(14.0)),
        Line2D([], [], color=_POSITIVE, linewidth=2),
        Line2D([], [], color=_NEGATIVE, linewidth=2),
    ]
    labels = [
        "input",
        "bias",
        *(a.label for a in Activation),
        "memory M=1",
        "memory M=2",
        "weight > 0",
        "weight < 0",
    ]
    ax.legend(
        handles, labels, loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=7, frameon=False
    )
    fitness = "?" if genome.fitness is None else f"{genome.fitness:.5g}"
    ax.set_title(
        f"{genome.num_hidden} hidden, {len(genome.edges)} edges, fitness {fitness}", fontsize=8
    )
    if path is not None:
        fig.savefig(path)
    return fig


def figure_to_array(fig: Figure) -> np.ndarray:
    """Render a figure with the Agg canvas to an ``(H, W, 3)`` uint8 RGB array."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def _radius(genome: Genome, n: int) -> float:
    return (_NODE_PT + 6 * genome.nodes[n].memory) / 2


def _node_colour(genome: Genome, n: int) -> str:
    node = genome.nodes[n]
    if node.kind == "input":
        return _INPUT_COLOUR
    if node.kind == "bias":
        return _BIAS_COLOUR
    return _ACTIVATION_COLOURS.get(node.activation, "white")  # type: ignore[arg-type]
