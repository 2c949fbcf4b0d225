"""Ctrl-C (SIGINT) stops a render or a training promptly with KeyboardInterrupt."""

import os
import signal
import threading
import time

import pytest

import pathguide
from conftest import CBOX


def interrupt_after(seconds):
    timer = threading.Timer(seconds, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    return timer


@pytest.mark.parametrize("integrator, kwargs", [
    ("path", {"time": 600.0}),
    ("path", {"spp": 1 << 22}),
    ("product", {"spp": 4, "passes": 1000}),  # interrupted in training
    ("ppg", {"spp": 1 << 22}),
])
def test_sigint_raises_keyboard_interrupt_promptly(integrator, kwargs):
    scene = pathguide.Scene(CBOX, resolution=(32, 32))
    start = time.monotonic()
    timer = interrupt_after(0.5)
    try:
        with pytest.raises(KeyboardInterrupt):
            pathguide.render(scene, integrator=integrator, **kwargs)
    finally:
        timer.cancel()
    elapsed = time.monotonic() - start
    assert elapsed < 5.0, f"took {elapsed:.1f} s"
    # Nothing is left cancelled: the next render runs to the end.
    assert pathguide.render(scene, integrator="path", spp=1).spp == 1


def test_sigint_stops_training():
    scene = pathguide.Scene(CBOX, resolution=(32, 32))
    start = time.monotonic()
    timer = interrupt_after(0.5)
    try:
        with pytest.raises(KeyboardInterrupt):
            pathguide.train(scene, integrator="vorba", passes=1000)
    finally:
        timer.cancel()
    assert time.monotonic() - start < 5.0
