"""Optional dependencies: a command that needs one names the extra that installs it.

``pip install platoonctl`` runs SUMO with every built-in rule and every shipped policy (a numpy
forward pass); training (``train``, ``compare``) needs torch, from ``pip install
'platoonctl[train]'``.
"""

from __future__ import annotations

from platoonctl.errors import PlatoonctlError

#: optional module -> the extra that installs it
EXTRAS = {"torch": "train"}


class MissingExtra(PlatoonctlError):
    """An optional dependency a command needs is not installed (CLI: one line, exit 2)."""


def require(module: str) -> None:
    """Import ``module`` (it is needed right after) or raise MissingExtra naming the extra."""
    import importlib

    try:
        importlib.import_module(module)
    except ImportError as exc:
        extra = EXTRAS.get(module, module)
        why = ("is not installed" if isinstance(exc, ModuleNotFoundError)
               else f"cannot be imported ({exc})")
        raise MissingExtra(
            f"needs {module}, which {why}: pip install 'platoonctl[{extra}]'") from None
