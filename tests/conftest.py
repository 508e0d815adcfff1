"""Shared fixtures: the paper's model and designs as gain sets (built by the real pipeline)."""
from __future__ import annotations

import atexit
import itertools
import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

from contract.scaling import Converter
from ports import free_port

PAPER_A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.632]])
PAPER_B = np.array([0.968, 0.264, 0.235])
PAPER_C = np.array([1.0, 0.0, 0.0])
PAPER_F = np.array([1.0, 0.632, 0.632 ** 2])
_KEY_IDS = itertools.count()
_KEY_ROOT = tempfile.mkdtemp(prefix="modal-pid-keys-")     # the whole suite, before any fixture runs
atexit.register(shutil.rmtree, _KEY_ROOT, True)
os.environ["MODAL_PID_KEY_FILE"] = os.path.join(_KEY_ROOT, "suite", "key")


@pytest.fixture(autouse=True, scope="session")
def _zenoh_off_the_default_port():
    """No test (nor any process a test starts) touches Zenoh's default port 7447."""
    import os
    port = free_port()
    old = os.environ.get("MODAL_PID_ZENOH_PORT")
    os.environ["MODAL_PID_ZENOH_PORT"] = str(port)
    yield port
    if old is None:
        os.environ.pop("MODAL_PID_ZENOH_PORT", None)
    else:
        os.environ["MODAL_PID_ZENOH_PORT"] = old


@pytest.fixture(autouse=True)
def _key_file_off_the_real_home(request, monkeypatch):
    """No test (nor any process a test starts) reads or writes the real default key file.

    ``$MODAL_PID_KEY_FILE`` (fieldbus.keyfile.KEY_ENV) points into a temp dir from import on
    (session fixtures included), and each test gets its own path there, absent until the
    test, a ``supervisor keygen`` or a bench/demo run makes it; subprocesses inherit it.
    """
    path = Path(_KEY_ROOT) / f"{next(_KEY_IDS)}-{re.sub(r'[^A-Za-z0-9_.-]', '_', request.node.name)[:40]}" / "key"
    monkeypatch.setenv("MODAL_PID_KEY_FILE", str(path))
    return path


@pytest.fixture(scope="session")
def converters():
    return Converter.from_range(12, -2.0, 4.0), Converter.from_range(12, -2.0, 2.0)


@pytest.fixture(scope="session")
def paper_unconstrained():
    from supervisor.pipeline import build
    from supervisor.spec import DesignSpec
    return build(DesignSpec(r=1.0, alpha=0.0, version=1))


@pytest.fixture(scope="session")
def paper_disk():
    from supervisor.pipeline import build
    from supervisor.spec import DesignSpec
    return build(DesignSpec(r=0.2, alpha=0.8, version=2))


@pytest.fixture
def buses():
    """Two python-can virtual buses on one fresh channel (a unit's side and its peer's), shut down after."""
    import uuid

    import can
    channel = f"test-{uuid.uuid4().hex}"
    a, b = can.Bus(interface="virtual", channel=channel), can.Bus(interface="virtual", channel=channel)
    yield a, b
    a.shutdown()
    b.shutdown()


@pytest.fixture
def env():
    """A unit (active version 5, HMAC key set) with its link, and a supervisor session; one free port.

    For the Zenoh link's tests (test_zenoh_link*.py); the key is ``linkhelpers.KEY``.
    """
    import contextlib

    from fieldbus.zenoh_session import open_session
    from linkhelpers import KEY
    from local_unit.unit import Unit
    from local_unit.zenoh_link import ZenohLink
    from zenoh_helpers import make_gs, plant_io
    port = free_port()
    with contextlib.ExitStack() as stack:
        unit = Unit(make_gs(5, key=KEY), setpoint=1.0)
        us = stack.enter_context(open_session(port=port))
        lk = stack.enter_context(ZenohLink(unit, us, key=KEY, telemetry_period_s=0.05))
        sup = stack.enter_context(open_session(port=port))
        yield type("Env", (), {"unit": unit, "link": lk, "sup": sup, "io": plant_io(), "port": port})
