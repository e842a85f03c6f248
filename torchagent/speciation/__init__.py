"""Speciation (paper section II.C): the distance of Eq. 5, uniqueness (Eq. 3), the minimum
spanning tree whose length is the diversity of Eq. 6, anchors, niche assignment and niche
sizing.

Every genome is summarised by a fixed-length count vector (:mod:`.distance`), so the
distance of Eq. 5 is a weighted L1 distance between two integer vectors and everything here
is vectorised numpy. The expensive part, the nearest other genome of every genome, comes
out of the minimum spanning tree of the population (:mod:`.tree`) that the diversity
measure of Eq. 6 needs anyway, computed on the distinct count vectors only; the niches
(:mod:`.niches`) are built around the most unique genomes it finds.
"""

from torchagent.speciation.distance import (
    N_COUNTS,
    N_NODE_COUNTS,
    count_vectors,
    distance,
    distance_matrix,
    distance_weights,
)
from torchagent.speciation.niches import Niches, niche_sizes, speciate
from torchagent.speciation.tree import SpanningTree, spanning_tree, uniqueness

__all__ = [
    "N_COUNTS",
    "N_NODE_COUNTS",
    "Niches",
    "SpanningTree",
    "count_vectors",
    "distance",
    "distance_matrix",
    "distance_weights",
    "niche_sizes",
    "spanning_tree",
    "speciate",
    "uniqueness",
]
