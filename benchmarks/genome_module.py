"""Forward time of a compiled genome: microseconds per call (one time step), eager and
TorchScript, at batch 1 and batch 1024, for both ways of forming the sums (dense blocks,
sparse gather/index_add).

Run as ``python benchmarks/genome_module.py`` (``--help`` for options). The genome is a
random ~30-node network (6 inputs + bias, 3 outputs, 20 hidden nodes, skip connections and
memory nodes), the size of an evolved Acrobot policy.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings

import numpy as np
import torch

from torchagent.nn import GenomeModule, compile_genome
from torchagent.reference import random_genome


def time_forward(
    module: GenomeModule | torch.jit.ScriptModule, obs: torch.Tensor, calls: int, warmup: int
) -> float:
    """Median wall time of one forward call in microseconds, after ``warmup`` calls."""
    module.reset_state()
    samples: list[float] = []
    with torch.no_grad():
        for _ in range(warmup):
            module(obs)
        for _ in range(calls):
            t0 = time.perf_counter()
            module(obs)
            samples.append(time.perf_counter() - t0)
    return statistics.median(samples) * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=2000, help="timed calls per case")
    parser.add_argument("--warmup", type=int, default=200, help="untimed calls first")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: default)")
    args = parser.parse_args()
    if args.threads > 0:
        torch.set_num_threads(args.threads)

    genome = random_genome(np.random.default_rng(args.seed), 6, 3, 20, edge_prob=0.15)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, float32, CPU")
    print(f"genome: {len(genome.nodes)} nodes, {len(genome.edges)} edges")
    print(f"median of {args.calls} calls, microseconds per call (one time step)")
    print(f"{'strategy':>8} {'batch':>6} {'eager us':>10} {'script us':>10}")
    for strategy in ("dense", "sparse"):
        module = compile_genome(genome, strategy=strategy)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            scripted = torch.jit.script(compile_genome(genome, strategy=strategy))
        for batch in (1, 1024):
            obs = torch.randn(batch, genome.n_inputs, generator=torch.Generator().manual_seed(0))
            eager_us = time_forward(module, obs, args.calls, args.warmup)
            script_us = time_forward(scripted, obs, args.calls, args.warmup)
            print(f"{strategy:>8} {batch:>6} {eager_us:>10.1f} {script_us:>10.1f}")


if __name__ == "__main__":
    main()
