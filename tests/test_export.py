"""TorchScript export: the file runs with plain ``torch.jit.load`` where torchagent cannot be
imported and gives the reference evaluator's outputs, memory included."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

from torchagent.export import GENOME_EXTRA_FILE, export_torchscript
from torchagent.genome import Genome
from torchagent.innovation import InnovationRegistry
from torchagent.nn import compile_genome
from torchagent.operators import MutationRates, initial_genome, mutate, remove_nodes
from torchagent.reference import ReferenceNetwork, random_genome

pytestmark = pytest.mark.filterwarnings("ignore:.*torch.jit.*:DeprecationWarning")

TOL = {torch.float32: 1e-5, torch.float64: 1e-10}
STEPS = 20

# Runs in a fresh interpreter, cwd outside the repository, with every torchagent import
# refused, so the file must carry everything it needs.
CHILD = textwrap.dedent(
    """
    import sys
    import warnings

    class _Block:
        def find_spec(self, name, path=None, target=None):
            if name == "torchagent" or name.startswith("torchagent."):
                raise ImportError("torchagent is blocked in this process")
            return None

    sys.meta_path.insert(0, _Block())
    sys.modules.pop("torchagent", None)
    try:
        import torchagent  # noqa: F401
    except ImportError:
        pass
    else:
        raise SystemExit("torchagent could be imported")

    import torch

    warnings.simplefilter("ignore", DeprecationWarning)
    cases = torch.load(sys.argv[1])
    results = {}
    for name, case in cases.items():
        net = torch.jit.load(case["path"])
        outs = []
        with torch.no_grad():
            for k, obs in enumerate(case["episodes"]):
                if k > 0:
                    net.reset_state()
                outs.append(torch.stack([net(x) for x in obs]))
            try:
                net(torch.zeros(1, case["n_inputs"] + 2, dtype=obs.dtype))
                error = ""
            except Exception as err:  # torch.jit.Error carries the module's message
                error = str(err)
        results[name] = {"outputs": outs, "error": error}
    if any(name.startswith("torchagent") for name in sys.modules):
        raise SystemExit("torchagent was imported")
    torch.save(results, sys.argv[2])
    """
)


def evolved_genomes(rng: np.random.Generator, count: int) -> list[Genome]:
    """Genomes grown and pruned (removed nodes) by the mutation operators."""
    registry = InnovationRegistry(3, 2)
    rates = MutationRates(weight=0.5, add_edge=0.03, add_node=0.08, activation=0.3, memory=0.3)
    out = []
    for _ in range(count):
        g = initial_genome(3, 2, registry, rng)
        for _ in range(6):
            g = remove_nodes(mutate(g, rates, 0.5, registry, rng), 0.15, registry, rng)
        out.append(g.validate())
    return out


def reference_outputs(genome: Genome, obs: np.ndarray) -> np.ndarray:
    nets = [ReferenceNetwork(genome) for _ in range(obs.shape[1])]
    return np.array(
        [[net.step(obs[t, b].tolist()) for b, net in enumerate(nets)] for t in range(len(obs))]
    )


def run_child(tmp_path: Path, cases: dict) -> dict:
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    cases_file = tmp_path / "cases.pt"
    results_file = tmp_path / "results.pt"
    torch.save(cases, cases_file)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run(
        [sys.executable, "-I", str(script), str(cases_file), str(results_file)],
        cwd=elsewhere,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    return torch.load(results_file)


def test_reloaded_file_matches_reference_without_torchagent(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    genomes = [
        random_genome(
            rng, int(rng.integers(1, 6)), int(rng.integers(1, 4)), int(rng.integers(0, 14))
        )
        for _ in range(16)
    ] + evolved_genomes(rng, 6)
    cases: dict = {}
    expected: dict = {}
    for k, genome in enumerate(genomes):
        dtype = torch.float64 if k % 2 else torch.float32
        # batch 4, then batch 1 and batch 2 after reset_state
        eps = [rng.normal(0.0, 1.5, (STEPS, b, genome.n_inputs)) for b in (4, 1, 2)]
        path = tmp_path / "nets" / f"net{k}.pt"
        if k % 3 == 0:
            export_torchscript(genome, path, dtype=dtype)
        else:
            module = compile_genome(genome, dtype=dtype)
            with torch.no_grad():  # mid-episode: the export must still start an episode
                module(torch.ones(3, genome.n_inputs, dtype=dtype))
            export_torchscript(module, path)
        name = f"net{k}"
        cases[name] = {
            "path": str(path),
            "episodes": [torch.tensor(e, dtype=dtype) for e in eps],
            "n_inputs": genome.n_inputs,
        }
        expected[name] = (dtype, genome.n_inputs, [reference_outputs(genome, e) for e in eps])

    results = run_child(tmp_path, cases)
    for name, (dtype, n_inputs, exp_eps) in expected.items():
        got_eps = results[name]["outputs"]
        for got, exp in zip(got_eps, exp_eps, strict=True):
            assert got.dtype == dtype
            assert got.shape == exp.shape
            assert np.abs(got.double().numpy() - exp).max() < TOL[dtype], name
        error = results[name]["error"]
        assert f"width {n_inputs + 2}" in error and f"{n_inputs} inputs" in error


def test_export_leaves_the_module_episode_alone(tmp_path: Path) -> None:
    genome = random_genome(np.random.default_rng(1), 3, 2, 6, memory_prob=1.0)
    obs = torch.tensor(np.random.default_rng(2).normal(size=(8, 2, 3)))
    module = compile_genome(genome, dtype=torch.float64)
    nets = [ReferenceNetwork(genome) for _ in range(2)]
    with torch.no_grad():
        for t, x in enumerate(obs):
            if t == 4:
                export_torchscript(module, tmp_path / "mid.pt")
            expected = [net.step(x[b].tolist()) for b, net in enumerate(nets)]
            assert np.abs(module(x).numpy() - np.array(expected)).max() < 1e-10


def test_file_carries_the_genome(tmp_path: Path) -> None:
    genome = random_genome(np.random.default_rng(3), 2, 2, 5)
    module = compile_genome(genome)
    with torch.no_grad():
        module.weight.add_(0.125)
    path = export_torchscript(module, tmp_path / "net.pt")
    extra = {GENOME_EXTRA_FILE: ""}
    torch.jit.load(str(path), _extra_files=extra)
    stored = Genome.from_json(extra[GENOME_EXTRA_FILE])
    assert stored == module.to_genome()
    assert stored != genome


def test_directory_path_is_refused(tmp_path: Path) -> None:
    genome = random_genome(np.random.default_rng(4), 2, 1, 2)
    with pytest.raises(IsADirectoryError, match="directory"):
        export_torchscript(genome, tmp_path)
    with pytest.raises(IsADirectoryError, match="directory"):
        export_torchscript(genome, str(tmp_path / "new") + os.sep)
    assert list(tmp_path.iterdir()) == []


def test_failed_write_keeps_the_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    genome = random_genome(np.random.default_rng(5), 2, 1, 3)
    path = tmp_path / "net.pt"
    export_torchscript(genome, path)
    good = path.read_bytes()

    def broken_save(module: object, f: object, **kwargs: object) -> None:
        f.write(b"half a file")  # type: ignore[attr-defined]
        raise OSError("disk full")

    monkeypatch.setattr(torch.jit, "save", broken_save)
    other = random_genome(np.random.default_rng(6), 2, 1, 3)
    with pytest.raises(OSError, match="disk full"):
        export_torchscript(other, path)
    assert path.read_bytes() == good
    assert [p.name for p in tmp_path.iterdir()] == ["net.pt"]


def test_bad_arguments(tmp_path: Path) -> None:
    genome = random_genome(np.random.default_rng(7), 2, 1, 2)
    with pytest.raises(TypeError, match="GenomeModule or a Genome"):
        export_torchscript(genome.to_dict(), tmp_path / "x.pt")  # type: ignore[arg-type]
    module = compile_genome(genome)
    with torch.no_grad():
        module.weight[0] = float("inf")
    with pytest.raises(ValueError, match="non-finite"):
        export_torchscript(module, tmp_path / "x.pt")
    assert list(tmp_path.iterdir()) == []
