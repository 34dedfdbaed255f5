"""Small tasks for the executor tests (importable by spawned workers and Ray workers)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np


def noisy_sum(cfg: dict[str, Any]) -> dict[str, Any]:
    """Deterministic in its config; logs each call to cfg['log'] so tests can count work."""
    if cfg.get("log"):
        with open(cfg["log"], "a") as f:
            f.write(f"{cfg['i']} {os.getpid()}\n")
    rng = np.random.default_rng([cfg["seed"], cfg["i"]])
    return {"i": cfg["i"], "value": float(rng.normal(size=1000).sum()), "pid": os.getpid()}


def fail_on(cfg: dict[str, Any]) -> dict[str, Any]:
    if cfg["i"] == cfg["bad"]:
        raise KeyboardInterrupt  # stands in for Ctrl-C in the middle of a run
    Path(cfg["log"]).open("a").write(f"{cfg['i']}\n")
    return {"i": cfg["i"]}
