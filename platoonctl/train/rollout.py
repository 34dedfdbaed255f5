"""The shared-reward rollout of PPO-CTDE: one batch of episodes x decision rounds, as the
analytic env and the SUMO env (``train.sumo_train.merge``) both hand it to the update."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch


class SharedRollout(NamedTuple):
    """E episodes x K rounds: the agent samples (observation, unit = k * E + e, sampled action,
    its log-probability) and per (round, episode) the critic's value, reward and done."""

    x: torch.Tensor
    unit: torch.Tensor
    act: torch.Tensor
    logp: torch.Tensor
    values: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    infos: list[dict[str, np.ndarray]]
