"""Shared fixtures: the paper's model and designs as gain sets (built by the real pipeline)."""
from __future__ import annotations

import argparse

import numpy as np
import pytest

from contract.scaling import Converter

PAPER_A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.632]])
PAPER_B = np.array([0.968, 0.264, 0.235])
PAPER_C = np.array([1.0, 0.0, 0.0])
PAPER_F = np.array([1.0, 0.632, 0.632 ** 2])


def design_args(*argv):
    from supervisor.cli.common import add_design_args
    p = argparse.ArgumentParser()
    add_design_args(p)
    return p.parse_args(list(argv))


@pytest.fixture(autouse=True, scope="session")
def _zenoh_off_the_default_port():
    """No test (nor any process a test starts) touches Zenoh's default port 7447."""
    import os
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    old = os.environ.get("MODAL_PID_ZENOH_PORT")
    os.environ["MODAL_PID_ZENOH_PORT"] = str(port)
    yield port
    if old is None:
        os.environ.pop("MODAL_PID_ZENOH_PORT", None)
    else:
        os.environ["MODAL_PID_ZENOH_PORT"] = old


@pytest.fixture(scope="session")
def converters():
    return Converter.from_range(12, -2.0, 4.0), Converter.from_range(12, -2.0, 2.0)


@pytest.fixture(scope="session")
def paper_unconstrained():
    from supervisor.pipeline import build
    return build(design_args("--r", "1", "--alpha", "0", "--version", "1"))


@pytest.fixture(scope="session")
def paper_disk():
    from supervisor.pipeline import build
    return build(design_args("--r", "0.2", "--alpha", "0.8", "--version", "2"))
