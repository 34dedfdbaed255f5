"""``experiment disturbance``'s options -> its grid: --quick shrinks only what was not given."""

from __future__ import annotations

import argparse

import pytest

from platoonctl.commands.experiment import _disturbance_config, register
from platoonctl.experiments import bridge
from platoonctl.experiments.disturbance import QUICK

pytestmark = pytest.mark.skipif(not bridge.available("sumo")[0], reason="no SUMO")


def _config(*argv: str):
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(["experiment", "disturbance", "--policies", "ps2,ps1", *argv])
    return _disturbance_config(args)[0]


def test_defaults_without_quick():
    cfg = _config()
    assert cfg.penetrations == (0.1, 0.2, 0.3, 0.4) and cfg.replications == 10


def test_quick_shrinks_what_was_not_given():
    cfg = _config("--quick")
    assert cfg.penetrations == QUICK["penetrations"] and cfg.replications == QUICK["replications"]


def test_quick_keeps_given_options_even_at_their_default_values():
    cfg = _config("--quick", "--replications", "10", "--penetrations", "0.1,0.2,0.3,0.4")
    assert cfg.penetrations == (0.1, 0.2, 0.3, 0.4) and cfg.replications == 10
    cfg = _config("--quick", "-R", "2")
    assert cfg.penetrations == QUICK["penetrations"] and cfg.replications == 2
