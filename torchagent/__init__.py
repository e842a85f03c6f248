"""torchagent: AGENT neuroevolution (Behjat et al., adaptive genomic evolution of neural
network topologies) in PyTorch."""

from torchagent.genome import FORMAT, Activation, EdgeGene, Genome, NodeGene

__all__ = ["FORMAT", "Activation", "EdgeGene", "Genome", "NodeGene"]
__version__ = "0.1.0"
