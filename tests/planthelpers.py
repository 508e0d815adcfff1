"""Shared helpers for the plant node's tests (test_plant_node*.py): python-can virtual buses and the integer reference.

Imported by the test modules (``from planthelpers import ...``); pytest puts this folder on sys.path.
"""
from __future__ import annotations

import can

from loophelpers import ADC, DAC, A, B, C, paper_gainset
from supervisor.intsim import simulate_integer


def virtual_bus(channel):
    """A python-can virtual bus on ``channel`` (one per node; every bus on a channel hears the others)."""
    return can.Bus(interface="virtual", channel=channel)


def integer_reference(design, steps, node=1, **kw):
    """What the loop must give: supervisor.intsim.simulate_integer for the paper design on the plant, set-point 1."""
    return simulate_integer(paper_gainset(design, node=node), A, B, C, ADC, DAC, steps, setpoint=1.0, **kw)
