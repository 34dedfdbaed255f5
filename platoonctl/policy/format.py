"""The policy file's format constants: what a trained policy's sidecar says it is, and which of
its recorded training settings a resumed training may change.

A leaf (it imports nothing of platoonctl): ``policy.drl`` writes these, ``platoonctl.schema``
checks them when a file is read back, ``train.ppo`` compares training settings on resume.
"""

from __future__ import annotations

#: the sidecar's (and the weights' metadata) "format"; another value is not a platoonctl policy
FORMAT = "platoonctl-drl-actor"
#: the sidecar's "format_version"; a file of another version is another platoonctl's
FORMAT_VERSION = 1

#: Args fields that may change between a run and its resumption
RESUMABLE = frozenset({"out", "iterations", "time_budget_s", "resume", "progress", "plot",
                       "checkpoint_every"})
