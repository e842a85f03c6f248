"""Reporters: what TensorBoardLogger writes is read back with TensorBoard's own reader and
compared with the stats the run returned; the console line."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tensorboard.plugins.hparams import plugin_data_pb2

from problems.supervised import XOR
from torchagent.config import CONTROLLED_RATES, AgentConfig
from torchagent.evolution import Agent, RunResult
from torchagent.reporters import (
    HPARAM_METRIC,
    HPARAM_METRICS,
    ConsoleLogger,
    TensorBoardLogger,
    format_line,
)

GENERATIONS = 3
LOAD_ALL = {"scalars": 0, "histograms": 0, "images": 0, "tensors": 0, "compressedHistograms": 0}


def run_xor(*callbacks: Any) -> RunResult:
    agent = Agent(XOR(), AgentConfig(population_size=20, generations=GENERATIONS), seed=0)
    return agent.run(callbacks=callbacks)


def read_run(log_dir: Path) -> EventAccumulator:
    acc = EventAccumulator(str(log_dir), size_guidance=LOAD_ALL)
    acc.Reload()
    return acc


@pytest.fixture(scope="module")
def logged_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, RunResult]:
    log_dir = tmp_path_factory.mktemp("tb") / "run"
    with TensorBoardLogger(log_dir, draw_every=2) as logger:
        result = run_xor(logger)
    return log_dir, result


def test_scalars_equal_the_returned_stats(logged_run: tuple[Path, RunResult]) -> None:
    log_dir, result = logged_run
    acc = read_run(log_dir)
    tags = set(acc.Tags()["scalars"])
    expected = {
        "fitness/best",
        "fitness/mean",
        "fitness/median",
        "fitness/best_so_far",
        "diversity/mst",
        "diversity/desired",
        "selection/n_t",
        "selection/n_w",
        "selection/ratio",
        "improvement/best",
        "improvement/average",
        "complexity/champion",
        "complexity/mean",
        "size/nodes_mean",
        "size/edges_mean",
        "size/hidden_mean",
        "niches/count",
        "cost/new_evaluated",
        "cost/evaluations",
        "cost/episodes",
        "cost/env_steps",
        "time/evaluation",
        "cost/seconds_per_generation",
        "cost/env_steps_per_second",
        *(f"rates/{name}" for name in CONTROLLED_RATES),
    }
    assert expected <= tags
    assert "niches/sizes" not in tags and "generation" not in tags  # a list; the step
    assert [s["generation"] for s in result.history] == list(range(1, GENERATIONS + 1))
    # Some stats come only in some generations (time/reproduce_init in the first).
    numeric = {k for s in result.history for k, v in s.items() if isinstance(v, (int, float))} - {
        "generation"
    }
    assert numeric <= tags
    for tag in sorted(numeric):
        having = [s for s in result.history if tag in s]
        events = acc.Scalars(tag)
        assert [e.step for e in events] == [s["generation"] for s in having], tag
        # Event files store scalars as float32.
        got = np.array([e.value for e in events], dtype=np.float32)
        want = np.array([s[tag] for s in having], dtype=np.float32)
        np.testing.assert_array_equal(got, want, err_msg=tag)
    seconds = [e.value for e in acc.Scalars("cost/seconds_per_generation")]
    assert all(s > 0 for s in seconds)
    # XOR takes no env steps: the throughput is exactly zero, not missing.
    assert [e.value for e in acc.Scalars("cost/env_steps_per_second")] == [0.0] * GENERATIONS


def test_histograms_config_text_and_hparams(logged_run: tuple[Path, RunResult]) -> None:
    log_dir, result = logged_run
    acc = read_run(log_dir)
    assert {"fitness/population", "size/nodes", "size/edges"} <= set(acc.Tags()["histograms"])
    for tag in ("fitness/population", "size/nodes", "size/edges"):
        assert [e.step for e in acc.Histograms(tag)] == list(range(1, GENERATIONS + 1))
    final = result.state.genomes
    last_nodes = acc.Histograms("size/nodes")[-1].histogram_value
    assert last_nodes.num == len(final)
    assert last_nodes.min == min(len(g.nodes) for g in final)
    assert last_nodes.max == max(len(g.nodes) for g in final)

    text_tag = "config/text_summary"
    assert text_tag in acc.Tags()["tensors"]
    events = acc.Tensors(text_tag)
    assert len(events) == 1  # written once, on the first call
    text = events[0].tensor_proto.string_val[0].decode()
    assert text.startswith("| field | value |")
    config = result.state.config.to_dict()
    for name, value in config.items():
        assert f"| {name} | {value} |" in text

    content = acc.PluginTagToContent("hparams")
    start = plugin_data_pb2.HParamsPluginData.FromString(
        content["_hparams_/session_start_info"]
    ).session_start_info
    assert start.hparams["population_size"].number_value == 20
    assert start.hparams["initial_topology"].string_value == config["initial_topology"]
    assert set(start.hparams) == set(config)
    experiment = plugin_data_pb2.HParamsPluginData.FromString(
        content["_hparams_/experiment"]
    ).experiment
    assert [m.name.tag for m in experiment.metric_infos] == list(HPARAM_METRICS)
    assert HPARAM_METRICS[0] == HPARAM_METRIC
    assert "_hparams_/session_end_info" in content
    # The hparams live in the run itself: no timestamped sub-run beside the event file.
    assert [p for p in log_dir.iterdir() if p.is_dir()] == []
    assert acc.Scalars(HPARAM_METRIC)[-1].value == pytest.approx(result.champion.fitness)


def test_champion_image_every_draw_every_and_at_close(logged_run: tuple[Path, RunResult]) -> None:
    acc = read_run(logged_run[0])
    assert acc.Tags()["images"] == ["champion"]
    images = acc.Images("champion")
    # draw_every=2 over generations 1..3: step 2, then the last champion at close.
    assert [e.step for e in images] == [2, 3]
    assert all(e.encoded_image_string.startswith(b"\x89PNG") for e in images)
    assert images[0].width > 100 and images[0].height > 100


def test_without_histograms_and_hparams_every_champion_is_drawn_once(tmp_path: Path) -> None:
    with TensorBoardLogger(tmp_path, draw_every=1, histogram_every=0, hparams=False) as logger:
        run_xor(logger)
    acc = read_run(tmp_path)
    # Every generation drawn, and close() does not draw the last one a second time.
    assert [e.step for e in acc.Images("champion")] == list(range(1, GENERATIONS + 1))
    assert acc.Tags()["histograms"] == []
    assert "fitness/best" in acc.Tags()["scalars"]
    assert acc.Tags()["tensors"] == ["config/text_summary"]
    with pytest.raises(KeyError):  # hparams=False: no hparams summaries at all
        acc.PluginTagToContent("hparams")


def test_closed_logger_refuses_and_bad_periods_are_rejected(tmp_path: Path) -> None:
    logger = TensorBoardLogger(tmp_path)
    logger.close()
    logger.close()  # harmless
    with pytest.raises(RuntimeError, match="closed"):
        run_xor(logger)
    with pytest.raises(ValueError, match="histogram_every"):
        TensorBoardLogger(tmp_path, histogram_every=-1)
    with pytest.raises(ValueError, match="draw_every"):
        TensorBoardLogger(tmp_path, draw_every=1.5)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="every"):
        ConsoleLogger(every=0)


def test_console_logger_prints_one_line_per_generation() -> None:
    buf = io.StringIO()
    result = run_xor(ConsoleLogger(stream=buf))
    lines = buf.getvalue().splitlines()
    assert len(lines) == GENERATIONS
    for line, stats in zip(lines, result.history, strict=True):
        assert line.startswith(f"gen {stats['generation']:>4}")
        assert f"best {stats['fitness/best']:.4g}" in line
        assert f"mean {stats['fitness/mean']:.4g}" in line
        assert f"D_t {stats['diversity/mst']:.4g}" in line
        assert f"N_T/N_W {stats['selection/n_t']}/{stats['selection/n_w']}" in line
        assert line.endswith(" s")

    sparse = io.StringIO()
    run_xor(ConsoleLogger(every=2, stream=sparse))
    assert [ln.split()[1] for ln in sparse.getvalue().splitlines()] == ["2"]


def test_format_line_marks_missing_values() -> None:
    line = format_line({"generation": 4, "fitness/best": float("-inf")})
    assert line == "gen    4  best -inf  mean ?  D_t ? / ?  N_T/N_W ?/?"


def test_an_unchanged_champion_is_logged_again_without_rendering_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Each due step logs the champion's image; a champion whose genes and fitness are
    those last drawn reuses that image (the same picture) instead of rendering it anew."""
    from torchagent import draw

    rendered: list[int] = []
    real = draw.draw_genome

    def counting(genome: Any, *args: Any, **kwargs: Any) -> Any:
        rendered.append(len(genome.edges))
        return real(genome, *args, **kwargs)

    monkeypatch.setattr(draw, "draw_genome", counting)
    result = run_xor()
    champion = result.champion
    changed = champion.with_fitness((champion.fitness or 0.0) + 1.0)
    logger = TensorBoardLogger(tmp_path, draw_every=1, histogram_every=0, hparams=False)
    for step, genome in enumerate((champion, champion, changed, changed), start=1):
        logger._last_champion, logger._last_step = genome, step
        logger._draw_champion(step)
    logger.close()
    assert len(rendered) == 2  # the first champion, then the one with another fitness
    images = read_run(tmp_path).Images("champion")
    assert [e.step for e in images] == [1, 2, 3, 4]
    assert images[0].encoded_image_string == images[1].encoded_image_string
    assert images[1].encoded_image_string != images[2].encoded_image_string
