"""Argparse option builders shared by commands: each module adds one group of options to a
parser (``add_*_options(parser)``) and turns the parsed values back into a config object.

Not commands themselves (those are in ``platoonctl.commands``); e.g. ``options.faults``: the
fault model's options of ``run``, ``train`` and ``experiment faults``.
"""
