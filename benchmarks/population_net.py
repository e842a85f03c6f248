"""Genome-steps per second of a whole population compiled into one :class:`PopulationNet`,
against looping over the genomes' own :class:`~torchagent.nn.GenomeModule` one by one.

A genome-step is one time step of one genome on one environment, so a call of a
population net over ``B = genomes x envs`` rows is ``B`` genome-steps. The population is
1000 realistic genomes for an Acrobot-sized task (6 inputs, 3 outputs): AGENT-initialised
genomes (:func:`~torchagent.initialization.initial_genome`, as ``initial_population`` makes
them) grown with the node and edge addition operators until each has 18..22 nodes and
60..85 edges, memory types drawn as evolution draws them. Each case runs at 1 and 8
environments per genome for the torch and the numba backend (float32, under
``torch.no_grad()``; the torch backend on ``--device``), after a warm-up, as the median
over ``--repeats`` rounds of ``--steps`` steps, each step also restarting the episode of
about 1 % of the rows (as finished episodes do). "compile ms" is the time to build the
program from the genomes; the numba kernels' one-off JIT compile is reported apart.

The baseline steps every GenomeModule on its own environments, one Python call per genome
per step, in the same process; its compile time is the 1000 ``compile_genome`` calls, and
ratios are against its speed.

``--threads N`` sets torch's and numba's thread counts (``--threads 1``: both serial, the
numba kernel being the one that never starts a thread pool); by default each library uses
its own default, every core.

Run: ``python benchmarks/population_net.py`` (``--help`` for options).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numba
import numpy as np
import torch

from torchagent.genome import Genome
from torchagent.initialization import initial_genome
from torchagent.innovation import InnovationRegistry
from torchagent.mutation import add_edges, add_nodes
from torchagent.nn import compile_genome
from torchagent.nn.population import Backend, PopulationNet, warm_up_numba

N_INPUTS, N_OUTPUTS = 6, 3
NODES = (18, 22)
EDGES = (60, 85)


def grow_population(size: int, rng: np.random.Generator) -> list[Genome]:
    """``size`` AGENT-initialised genomes grown by the addition operators to NODES nodes and
    EDGES edges (each genome draws its own targets in those ranges)."""
    registry = InnovationRegistry(N_INPUTS, N_OUTPUTS)
    genomes: list[Genome] = []
    while len(genomes) < size:
        n_target = int(rng.integers(NODES[0], NODES[1] + 1))
        e_target = int(rng.integers(EDGES[0], EDGES[1] + 1))
        g = initial_genome(N_INPUTS, N_OUTPUTS, registry, rng)
        # Rates of about one addition per call, so that the targets are met, not overshot.
        while len(g.nodes) < n_target:
            g = add_nodes(g, 1.0 / len(g.edges), registry, rng)
        while len(g.edges) < e_target:
            g = add_edges(g, 1.0 / len(g.nodes), registry, rng)
        # The Poisson draw of initial hidden nodes can start a genome past the ranges.
        if len(g.nodes) <= NODES[1] and len(g.edges) <= EDGES[1]:
            genomes.append(g.validate())
    return genomes


def median_s(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def time_loop(genomes: list[Genome], envs: int, args: argparse.Namespace) -> tuple[float, float]:
    """(compile seconds, genome-steps per second) of looping over the GenomeModules."""
    device = torch.device(args.device)
    t0 = time.perf_counter()
    modules = [compile_genome(g, device=device) for g in genomes]
    compile_s = time.perf_counter() - t0
    obs = torch.randn(len(genomes) * envs, N_INPUTS, generator=torch.Generator().manual_seed(0))
    chunks = obs.to(device).split(envs)

    def loop() -> None:
        with torch.no_grad():
            for _ in range(args.baseline_steps):
                for m, o in zip(modules, chunks, strict=True):
                    m(o)
        if device.type == "cuda":
            torch.cuda.synchronize()

    loop()
    seconds = median_s(loop, max(1, args.repeats // 2))
    return compile_s, args.baseline_steps * len(genomes) * envs / seconds


def time_net(
    genomes: list[Genome], envs: int, backend: Backend, args: argparse.Namespace
) -> tuple[float, float]:
    """(compile seconds, genome-steps per second) of one PopulationNet; each step also
    restarts the episode of about 1 % of the rows, as finished episodes do."""
    device = torch.device("cpu" if backend == "numba" else args.device)
    threads = args.threads if args.threads > 0 else None

    def build() -> PopulationNet:
        return PopulationNet(genomes, envs, backend=backend, device=device, threads=threads)

    compile_s = median_s(build, 3)
    net = build()
    rng = np.random.default_rng(1)
    batch = len(genomes) * envs
    obs_np = rng.normal(0.0, 1.0, (batch, N_INPUTS)).astype(np.float32)
    resets_np = rng.random((args.steps, batch)) < 0.01
    obs: np.ndarray | torch.Tensor = obs_np
    resets: list[np.ndarray] | list[torch.Tensor] = list(resets_np)
    if backend == "torch":
        obs = torch.as_tensor(obs_np, device=device)
        resets = [torch.as_tensor(m, device=device) for m in resets_np]

    def steps() -> None:
        with torch.no_grad():
            for m in resets:
                net(obs)
                net.reset_state(m)
        if device.type == "cuda":
            torch.cuda.synchronize()

    steps()
    return compile_s, args.steps * batch / median_s(steps, args.repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--genomes", type=int, default=1000)
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 8])
    parser.add_argument("--steps", type=int, default=50, help="steps per timed round")
    parser.add_argument("--repeats", type=int, default=5, help="timed rounds (median)")
    parser.add_argument("--baseline-steps", type=int, default=5)
    parser.add_argument("--device", default="cpu", help="device of the torch backend")
    parser.add_argument(
        "--threads", type=int, default=0, help="torch and numba threads (0: their defaults)"
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    backends: list[Backend] = ["torch", "numba"]
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    numba_threads = args.threads if args.threads > 0 else numba.get_num_threads()

    genomes = grow_population(args.genomes, np.random.default_rng(args.seed))
    nodes = [len(g.nodes) for g in genomes]
    edges = [len(g.edges) for g in genomes]
    memory = sum(n.memory != 0 for g in genomes for n in g.nodes.values())
    print(
        f"torch {torch.__version__}, torch threads {torch.get_num_threads()}, numba threads "
        f"{numba_threads}, float32, torch backend on {args.device}"
    )
    print(
        f"{len(genomes)} genomes, nodes {min(nodes)}..{max(nodes)} "
        f"(mean {np.mean(nodes):.1f}), edges {min(edges)}..{max(edges)} "
        f"(mean {np.mean(edges):.1f}), {memory} memory nodes"
    )
    for envs in sorted({min(e, 2) for e in args.envs}):
        jit_s = warm_up_numba(envs_per_genome=envs, threads=args.threads or None)
        kind = "one-env" if envs == 1 else "lane"
        print(f"numba {kind} kernel JIT compile (once per process and dtype): {jit_s:.2f} s")
    print(f"{'backend':>9} {'envs':>5} {'compile ms':>11} {'genome-steps/s':>15} {'x loop':>7}")
    for envs in args.envs:
        compile_s, base = time_loop(genomes, envs, args)
        print(f"{'loop':>9} {envs:>5} {compile_s * 1e3:>11.1f} {base:>15,.0f} {1.0:>7.1f}")
        for backend in backends:
            compile_s, rate = time_net(genomes, envs, backend, args)
            print(
                f"{backend:>9} {envs:>5} {compile_s * 1e3:>11.1f} {rate:>15,.0f} "
                f"{rate / base:>7.1f}"
            )


if __name__ == "__main__":
    main()
