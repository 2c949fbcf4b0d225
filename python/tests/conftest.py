"""Shared fixtures of the pathguide Python tests: small renders of the repository's scenes."""

import os
import pathlib
import shutil

import pytest

import pathguide

REPO = pathlib.Path(__file__).resolve().parents[2]
CBOX = REPO / "scenes" / "cbox" / "scene.xml"


@pytest.fixture(scope="session")
def cbox():
    """The Cornell box at 32x32 (the scene's own 64 spp)."""
    return pathguide.Scene(str(CBOX), resolution=(32, 32))


def cli_binary():
    """The ``pathguide`` binary: $PATHGUIDE_BIN, else target/release or target/debug, else None."""
    env = os.environ.get("PATHGUIDE_BIN")
    if env:
        return env if os.path.exists(env) else None
    for profile in ("release", "debug"):
        p = REPO / "target" / profile / "pathguide"
        if p.exists():
            return str(p)
    return shutil.which("pathguide")
