"""SIGINT/SIGTERM -> Interrupted in every command, even when Python swallows the first raise."""

from __future__ import annotations

import os
import signal
import time
import weakref

import pytest

from platoonctl.cli import _signals_interrupt
from platoonctl.errors import Interrupted, signals_deferred


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_in_a_weakref_callback_is_delivered_again(sig):
    # a signal landing in a weakref callback (as in importlib's module-lock cleanup) raises
    # there, where Python swallows the exception ("Exception ignored in ..."); the command must
    # still stop
    class Obj:
        pass

    def callback(_ref):
        os.kill(os.getpid(), sig)
        sum(range(10_000))  # bytecode after the signal: the handler raises here

    with pytest.raises(Interrupted) as exc, _signals_interrupt():
        obj = Obj()
        ref = weakref.ref(obj, callback)
        del obj
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60:  # the re-delivered signal ends this loop
            pass
    assert exc.value.signum == sig and exc.value.exit_code == 128 + sig
    assert ref() is None


def test_handlers_are_restored_after_the_command():
    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    with _signals_interrupt():
        assert signal.getsignal(signal.SIGTERM) not in before
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_inside_a_deferred_block_is_raised_at_its_end(sig):
    # train writes a progress row and snapshots the same iteration in one such block: a signal
    # between the two once left a row the checkpoint did not hold
    done = []
    with pytest.raises(Interrupted) as exc, _signals_interrupt():
        with signals_deferred():
            os.kill(os.getpid(), sig)
            sum(range(10_000))  # bytecode after the signal: the handler has run by now
            done.append("row")
            done.append("snapshot")
        done.append("after")  # never reached: raised as the block ends
    assert done == ["row", "snapshot"] and exc.value.signum == sig
