"""benchmarks/_runs.py: a benchmark run paused part way and resumed (in later calls, as
across working sessions) gives the record of an unpaused run."""

from __future__ import annotations

from pathlib import Path

import pytest

from benchmarks import _runs

SMALL = {"population_size": 10, "generations": 4, "validation_starts": 3, "scenarios": 2}


def test_a_paused_run_resumes_to_the_same_record(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(_runs, "RESULTS", tmp_path)
    whole = _runs.run("whole", "cartpole", 3, SMALL)
    pieces = 0
    while True:
        pieces += 1
        got = _runs.run_or_pause("paused", "cartpole", 3, SMALL, pause_after=0.0)
        if got is not None:
            break
        part = tmp_path / "paused" / "partial"
        assert len(list(part.glob("*.ckpt"))) == 1 and len(list(part.glob("*.json"))) == 1
        # What paper.py's table reads of a paused run: its partial record, not a record.
        done = _runs.recorded("paused", "cartpole", 3, SMALL, partial=True)
        assert done is not None and done["pieces"] == pieces
        assert len(done["history"]) == pieces
        assert _runs.recorded("paused", "cartpole", 3, SMALL) is None
        assert pieces < 10
    assert pieces == SMALL["generations"] and got["pieces"] == pieces
    assert whole["pieces"] == 1
    for key in ("curves", "champion", "training_champion", "train_fitness", "test_mean",
                "training_champion_test_mean", "episodes", "env_steps"):  # fmt: skip
        assert got[key] == whole[key], key
    assert not list((tmp_path / "paused" / "partial").iterdir())  # cleaned up when done
    assert _runs.recorded("paused", "cartpole", 3, SMALL, partial=True) is None
    # Recorded: a later call returns the record without running.
    assert _runs.run_or_pause("paused", "cartpole", 3, SMALL, pause_after=0.0) == got


def test_a_stale_pause_starts_again(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(_runs, "RESULTS", tmp_path)
    assert _runs.run_or_pause("r", "cartpole", 0, SMALL, pause_after=0.0) is None
    part = next((tmp_path / "r" / "partial").glob("*.json"))
    part.write_text(part.read_text().replace('"population_size": 10', '"population_size": 12'))
    record = _runs.run_or_pause("r", "cartpole", 0, SMALL)
    assert record is not None and record["pieces"] == 1
    assert record == _runs.run("fresh", "cartpole", 0, SMALL) | {"seconds": record["seconds"]}
