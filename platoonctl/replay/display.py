"""An X display for sumo-gui: the user's ``DISPLAY``, or a private Xvfb for headless screenshots."""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

from platoonctl.errors import PlatoonctlError


def _display_free(n: int) -> bool:
    return not (Path(f"/tmp/.X{n}-lock").exists() or Path(f"/tmp/.X11-unix/X{n}").exists())


@contextlib.contextmanager
def xvfb(width: int, height: int, first: int = 90, tries: int = 60) -> Iterator[str]:
    """Start Xvfb on the first free display >= ``first``; yield ":N"; stop it afterwards."""
    binary = shutil.which("Xvfb")
    if binary is None:
        raise PlatoonctlError("no DISPLAY and Xvfb is not installed (apt-get install xvfb)")
    for n in range(first, first + tries):
        if not _display_free(n):
            continue
        proc = subprocess.Popen(
            [binary, f":{n}", "-screen", "0", f"{width}x{height}x24", "-nolisten", "tcp"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        socket = Path(f"/tmp/.X11-unix/X{n}")
        deadline = time.monotonic() + 10.0
        while proc.poll() is None and not socket.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        if proc.poll() is not None or not socket.exists():  # lost a race for :n, try the next
            if proc.poll() is None:
                proc.terminate()
                proc.wait()
            continue
        try:
            yield f":{n}"
        finally:
            proc.terminate()  # our own Xvfb, by its pid
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        return
    raise PlatoonctlError(f"could not start Xvfb on displays :{first}..:{first + tries - 1}")


@contextlib.contextmanager
def display_for(headless: bool, width: int, height: int) -> Iterator[str]:
    """The display to use: ``DISPLAY`` when set, else (only when ``headless``) a private Xvfb."""
    current = os.environ.get("DISPLAY")
    if current:
        yield current
        return
    if not headless:
        raise PlatoonctlError(
            "no DISPLAY to open sumo-gui on: run it in a desktop session, or use --screenshot FILE "
            "(headless, under Xvfb)"
        )
    with xvfb(width, height) as disp:
        yield disp
