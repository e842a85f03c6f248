"""TorchScript export: the file runs with plain ``torch.jit.load`` where torchagent cannot be
imported and gives the reference evaluator's outputs, memory included."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
import textwrap
from collections.abc import Callable
from pathlib import Path

import numpy as np
import onnx
import onnxruntime  # noqa: F401  (the [dev] extra: a broken install fails here, never skips)
import onnxscript  # noqa: F401
import pytest
import torch
from _genomes import evolved_genomes

from torchagent.export import (
    GENOME_EXTRA_FILE,
    META_EXTRA_FILE,
    GenomeStep,
    export_onnx,
    export_torch_export,
    export_torchscript,
)
from torchagent.genome import Genome
from torchagent.nn import compile_genome
from torchagent.nn.module import Strategy
from torchagent.reference import ReferenceNetwork, random_genome

pytestmark = [
    pytest.mark.filterwarnings("ignore:.*torch.jit.*:DeprecationWarning"),
    # torch's own exporters, not torchagent, trip these.
    pytest.mark.filterwarnings("ignore:.*LeafSpec.*:FutureWarning"),
]

TOL = {torch.float32: 1e-5, torch.float64: 1e-10}
STEPS = 20

# Every child runs in a fresh interpreter, cwd outside the repository, with every torchagent
# import refused, so the file must carry everything it needs.
BLOCK_TORCHAGENT = textwrap.dedent(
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
    """
)

CHILD = BLOCK_TORCHAGENT + textwrap.dedent(
    """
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


def reference_outputs(genome: Genome, obs: np.ndarray) -> np.ndarray:
    nets = [ReferenceNetwork(genome) for _ in range(obs.shape[1])]
    return np.array(
        [[net.step(obs[t, b].tolist()) for b, net in enumerate(nets)] for t in range(len(obs))]
    )


def run_isolated(
    tmp_path: Path, child: str, *args: str, timeout: float = 120
) -> subprocess.CompletedProcess[str]:
    """Run the script ``child`` (it starts with :data:`BLOCK_TORCHAGENT`) in a fresh
    interpreter (``-I``, no PYTHONPATH, cwd outside the repository); it must succeed."""
    script = tmp_path / "child.py"
    script.write_text(child)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir(exist_ok=True)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run(
        [sys.executable, "-I", str(script), *args],
        cwd=elsewhere,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert proc.returncode == 0, proc.stderr
    return proc


def run_child(tmp_path: Path, cases: dict, child: str = CHILD) -> dict:
    cases_file = tmp_path / "cases.pt"
    results_file = tmp_path / "results.pt"
    torch.save(cases, cases_file)
    run_isolated(tmp_path, child, str(cases_file), str(results_file))
    return torch.load(results_file)


def test_reloaded_file_matches_reference_without_torchagent(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    genomes = [
        random_genome(
            rng, int(rng.integers(1, 6)), int(rng.integers(1, 4)), int(rng.integers(0, 14))
        )
        for _ in range(16)
    ] + evolved_genomes(rng, 6)[0]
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


# ---------------------------------------------------------------- functional exports
# The child runs each program over "runs": a run is (obs (T, B, n_inputs), first (T, B)),
# the state carried from step to step within a run, so a row whose `first` is set again
# starts a new episode on top of a stale history (a reset). Each run starts from a junk
# history: at a first step it must not be read.
STEP_CHILD = BLOCK_TORCHAGENT + textwrap.dedent(
    """
    import json

    import torch

    warnings.simplefilter("ignore")
    cases = torch.load(sys.argv[1])
    results = {}
    for name, case in cases.items():
        if case["format"] == "torch.export":
            extra = {"torchagent.json": ""}
            program = torch.export.load(case["path"], extra_files=extra).module()
            meta = json.loads(extra["torchagent.json"])

            def run(obs, u1, u2, first, program=program):
                with torch.no_grad():
                    return program(obs, u1, u2, first)
        else:
            import onnx
            import onnxruntime

            props = {p.key: p.value for p in onnx.load(case["path"]).metadata_props}
            meta = json.loads(props["torchagent.json"])
            session = onnxruntime.InferenceSession(
                case["path"], providers=["CPUExecutionProvider"]
            )

            def run(obs, u1, u2, first, session=session):
                feed = {"obs": obs, "u1": u1, "u2": u2, "first": first}
                outs = session.run(None, {k: v.numpy() for k, v in feed.items()})
                return tuple(torch.from_numpy(o) for o in outs)

        dtype = getattr(torch, meta["dtype"])
        n = meta["n_state"]
        outs = []
        for obs, first in case["runs"]:
            b = obs.shape[1]
            u1 = torch.full((b, n), 7.5, dtype=dtype)
            u2 = torch.full((b, n), -3.0, dtype=dtype)
            steps = []
            for t in range(len(obs)):
                out, u1, u2 = run(obs[t], u1, u2, first[t])
                assert u1.shape == (b, n) and u2.shape == (b, n)
                steps.append(out)
            outs.append(torch.stack(steps))
        try:
            # Two columns too many, every other size right (a fixed batch included), so
            # that the width alone is wrong.
            b = meta["batch"] or 1
            bad = torch.zeros(b, meta["n_inputs"] + 2, dtype=dtype)
            run(bad, torch.zeros(b, n, dtype=dtype), torch.zeros(b, n, dtype=dtype),
                torch.ones(b, dtype=torch.bool))
            error = ""
        except Exception as err:
            error = type(err).__name__ + ": " + str(err)
        results[name] = {"outputs": outs, "meta": meta, "error": error}
    if any(name.startswith("torchagent") for name in sys.modules):
        raise SystemExit("torchagent was imported")
    torch.save(results, sys.argv[2])
    """
)


def make_runs(
    rng: np.random.Generator, n_inputs: int, batches: list[int]
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per batch size, STEPS observations and a reset mask: every row starts at step 0,
    one more episode boundary for all rows in the middle, and random per-row resets."""
    runs = []
    for b in batches:
        obs = rng.normal(0.0, 1.5, (STEPS, b, n_inputs))
        first = rng.random((STEPS, b)) < 0.1
        first[0] = True
        first[STEPS // 2] = True
        runs.append((obs, first))
    return runs


def reference_runs(genome: Genome, runs: list[tuple[np.ndarray, np.ndarray]]) -> list[np.ndarray]:
    expected = []
    for obs, first in runs:
        nets = [ReferenceNetwork(genome) for _ in range(obs.shape[1])]
        out = np.zeros((len(obs), obs.shape[1], genome.n_outputs))
        for t in range(len(obs)):
            for b, net in enumerate(nets):
                if first[t, b]:
                    net.reset()
                out[t, b] = net.step(obs[t, b].tolist())
        expected.append(out)
    return expected


def step_cases(
    tmp_path: Path, export: Callable[..., Path], fmt: str, count: int, seed: int
) -> tuple[dict, dict]:
    """Genomes of every shape exported every way (genome or mid-episode module, dtype,
    strategy, dynamic or fixed batch), with their runs and the reference outputs."""
    rng = np.random.default_rng(seed)
    genomes = [
        random_genome(
            rng, int(rng.integers(1, 6)), int(rng.integers(1, 4)), int(rng.integers(0, 14))
        )
        for _ in range(count - 2)
    ] + evolved_genomes(rng, 2)[0]
    cases: dict = {}
    expected: dict = {}
    for k, genome in enumerate(genomes):
        dtype = torch.float64 if k % 2 else torch.float32
        batch = 3 if k % 4 == 1 else None
        path = tmp_path / fmt / f"net{k}.bin"
        if k % 3 == 0:
            export(genome, path, dtype=dtype, batch=batch)
        else:
            strategy: Strategy = "sparse" if k % 3 == 1 else "dense"
            module = compile_genome(genome, dtype=dtype, strategy=strategy)
            with torch.no_grad():
                module(torch.ones(3, genome.n_inputs, dtype=dtype))
            export(module, path, batch=batch)
        runs = make_runs(rng, genome.n_inputs, [3, 3] if batch else [4, 1, 2])
        name = f"{fmt}{k}"
        cases[name] = {
            "format": fmt,
            "path": str(path),
            "runs": [
                (torch.tensor(o, dtype=dtype), torch.tensor(f, dtype=torch.bool)) for o, f in runs
            ],
        }
        n_state = compile_genome(genome).n_noninput
        expected[name] = (dtype, batch, genome, n_state, reference_runs(genome, runs))
    return cases, expected


def check_step_results(results: dict, expected: dict) -> None:
    for name, (dtype, batch, genome, n_state, exp_runs) in expected.items():
        got = results[name]
        assert got["meta"] == {
            "format": "torchagent.step/1",
            "inputs": ["obs", "u1", "u2", "first"],
            "outputs": ["out", "u1_new", "u2_new"],
            "n_inputs": genome.n_inputs,
            "n_outputs": genome.n_outputs,
            "n_state": n_state,
            "dtype": str(dtype).removeprefix("torch."),
            "batch": batch,
        }, name
        for out, exp in zip(got["outputs"], exp_runs, strict=True):
            assert out.dtype == dtype
            assert out.shape == exp.shape
            assert np.abs(out.double().numpy() - exp).max() < TOL[dtype], name
        n_in = genome.n_inputs
        if name.startswith("onnx"):
            # onnxruntime names the input, the dimension, what it got and what it expected.
            wrong_width = rf"input: obs for the following indices\s+index: 1 Got: {n_in + 2} "
            wrong_width += rf"Expected: {n_in}\b"
        else:
            # torch.export's guard on the traced width.
            wrong_width = rf"Guard failed: obs\.size\(\)\[1\] == {n_in}\b"
        assert re.search(wrong_width, got["error"]), f"{name}: {got['error']!r}"


def test_torch_export_reloaded_matches_reference_without_torchagent(tmp_path: Path) -> None:
    cases, expected = step_cases(tmp_path, export_torch_export, "torch.export", 8, 10)
    check_step_results(run_child(tmp_path, cases, STEP_CHILD), expected)


def test_onnx_reloaded_matches_reference_without_torchagent(tmp_path: Path) -> None:
    cases, expected = step_cases(tmp_path, export_onnx, "onnx", 6, 11)
    check_step_results(run_child(tmp_path, cases, STEP_CHILD), expected)


@pytest.mark.parametrize("strategy", ["dense", "sparse"])
def test_step_function_equals_the_module(strategy: Strategy) -> None:
    rng = np.random.default_rng(12)
    genome = random_genome(rng, 3, 2, 10, memory_prob=0.8)
    module = compile_genome(genome, dtype=torch.float64, strategy=strategy)
    with torch.no_grad():
        module(torch.ones(2, 3, dtype=torch.float64))
    u1_before = module.u1.clone()
    step = GenomeStep(module)
    assert torch.equal(module.u1, u1_before)  # the module's episode is not touched
    module.reset_state()
    obs = torch.tensor(rng.normal(size=(STEPS, 5, 3)))
    u1 = u2 = torch.zeros(5, step.n_state, dtype=torch.float64)
    first = torch.ones(5, dtype=torch.bool)
    with torch.no_grad():
        for x in obs:
            out, u1, u2 = step(x, u1, u2, first)
            first = torch.zeros(5, dtype=torch.bool)
            assert torch.allclose(out, module(x), rtol=0.0, atol=1e-12)
            assert torch.allclose(u1, module.u1, rtol=0.0, atol=1e-12)
            assert torch.allclose(u2, module.u2, rtol=0.0, atol=1e-12)


def test_torch_export_carries_the_genome(tmp_path: Path) -> None:
    genome = random_genome(np.random.default_rng(13), 2, 2, 5)
    module = compile_genome(genome)
    with torch.no_grad():
        module.weight.add_(0.125)
    path = export_torch_export(module, tmp_path / "net.pt2")
    extra = {GENOME_EXTRA_FILE: "", META_EXTRA_FILE: ""}
    torch.export.load(path, extra_files=extra)
    assert Genome.from_json(extra[GENOME_EXTRA_FILE]) == module.to_genome()
    assert json.loads(extra[META_EXTRA_FILE])["n_state"] == module.n_noninput


def test_onnx_carries_the_genome(tmp_path: Path) -> None:
    genome = random_genome(np.random.default_rng(14), 2, 2, 5)
    module = compile_genome(genome)
    with torch.no_grad():
        module.weight.add_(0.125)
    path = export_onnx(module, tmp_path / "net.onnx", batch=2)
    model = onnx.load(path)
    props = {p.key: p.value for p in model.metadata_props}
    assert Genome.from_json(props[GENOME_EXTRA_FILE]) == module.to_genome()
    assert json.loads(props[META_EXTRA_FILE])["batch"] == 2
    assert [i.name for i in model.graph.input] == ["obs", "u1", "u2", "first"]
    assert [o.name for o in model.graph.output] == ["out", "u1_new", "u2_new"]


FUNCTIONAL = [
    pytest.param(export_torch_export, id="torch.export"),
    pytest.param(export_onnx, id="onnx"),
]


@pytest.mark.parametrize("export", FUNCTIONAL)
def test_functional_export_refuses_bad_arguments(
    tmp_path: Path, export: Callable[..., Path]
) -> None:
    genome = random_genome(np.random.default_rng(15), 2, 1, 2)
    with pytest.raises(IsADirectoryError, match="directory"):
        export(genome, tmp_path)
    with pytest.raises(IsADirectoryError, match="directory"):
        export(genome, str(tmp_path / "new") + os.sep)
    with pytest.raises(TypeError, match="GenomeModule or a Genome"):
        export(genome.to_dict(), tmp_path / "x.bin")
    for batch in (0, -2, True, 2.0, "4"):
        with pytest.raises(ValueError, match="batch"):
            export(genome, tmp_path / "x.bin", batch=batch)
    module = compile_genome(genome)
    with torch.no_grad():
        module.weight[0] = float("nan")
    with pytest.raises(ValueError, match="non-finite"):
        export(module, tmp_path / "x.bin")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("export", FUNCTIONAL)
def test_functional_export_failed_write_keeps_the_old_file(
    tmp_path: Path, export: Callable[..., Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    genome = random_genome(np.random.default_rng(16), 2, 1, 3)
    path = tmp_path / "net.bin"
    export(genome, path)
    good = path.read_bytes()

    def broken_fsync(fd: int) -> None:
        raise OSError("disk full")

    # The whole new file is written to the temp file; the failure comes before the rename.
    monkeypatch.setattr(os, "fsync", broken_fsync)
    other = random_genome(np.random.default_rng(17), 2, 1, 3)
    with pytest.raises(OSError, match="disk full"):
        export(other, path)
    assert path.read_bytes() == good
    assert [p.name for p in tmp_path.iterdir()] == ["net.bin"]


def test_torch_export_save_failure_keeps_the_old_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    genome = random_genome(np.random.default_rng(18), 2, 1, 3)
    path = tmp_path / "net.pt2"
    export_torch_export(genome, path)
    good = path.read_bytes()

    def broken_save(program: object, f: object, **kwargs: object) -> None:
        f.write(b"half a file")  # type: ignore[attr-defined]
        raise RuntimeError("serialisation failed")

    monkeypatch.setattr(torch.export, "save", broken_save)
    with pytest.raises(RuntimeError, match="serialisation failed"):
        export_torch_export(random_genome(np.random.default_rng(19), 2, 1, 3), path)
    assert path.read_bytes() == good
    assert [p.name for p in tmp_path.iterdir()] == ["net.pt2"]


def test_onnx_missing_packages_say_how_to_install(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = importlib.util.find_spec

    def without_onnx(name: str, *args: object) -> object:
        return None if name == "onnxscript" else real(name, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(importlib.util, "find_spec", without_onnx)
    genome = random_genome(np.random.default_rng(20), 2, 1, 2)
    with pytest.raises(ImportError, match=r"onnxscript.*pip install torchagent\[onnx\]"):
        export_onnx(genome, tmp_path / "net.onnx")
    assert list(tmp_path.iterdir()) == []
