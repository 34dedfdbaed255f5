"""A signal whose exception a library swallowed still ends a training, with its checkpoint."""

from __future__ import annotations

import signal
from pathlib import Path
from types import SimpleNamespace

import pytest

from platoonctl.errors import Interrupted, PendingSignal, note_signal
from platoonctl.train.common import CsvLog, load_checkpoint, run_iterations


def test_pending_signal_stops_the_loop_after_the_step(tmp_path: Path) -> None:
    args = SimpleNamespace(progress=False, iterations=100, time_budget_s=None,
                           episodes_per_iter=1, val_every=1000, checkpoint_every=1000)
    steps: list[int] = []

    def step() -> dict:
        steps.append(1)
        if len(steps) == 3:
            try:  # a handler's exception raised where it cannot propagate (e.g. a __del__)
                note_signal(signal.SIGTERM)
                raise Interrupted(signal.SIGTERM)
            except BaseException:  # noqa: BLE001 - the library that swallows it
                pass
        return {"reward": 0.0, "r_capacity": 0.0, "gh": 0.0}

    ckpt = tmp_path / "checkpoint.pt"
    try:
        with pytest.raises(Interrupted) as exc:
            run_iterations(desc="t", args=args, start=0, wall=0.0, step=step,
                           validate=lambda: {}, actor=None, best={"reward": -1e9},
                           snapshot=lambda it, wall: {"iteration": it, "wall_s": wall},
                           export_last=lambda it, wall: None,
                           log=CsvLog(tmp_path / "progress.csv", ["iteration", "reward"]),
                           ckpt_path=ckpt)
    finally:
        note_signal(None)
    assert exc.value.signum == signal.SIGTERM and len(steps) == 3  # not all 100 iterations
    assert load_checkpoint(ckpt)["iteration"] == 2  # the last completed iteration
    assert PendingSignal.signum is None
