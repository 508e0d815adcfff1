"""How the rig runs: :class:`RigConfig` (plain values, checked at construction) and the choice of bus.

:mod:`supervisor.rig` runs a design with one; ``supervisor bench`` and ``supervisor demo`` map their
flags to it.
"""
from __future__ import annotations

import math
import os
import uuid
from dataclasses import dataclass

from . import busload

__all__ = ["IN_PROCESS_BUSES", "NO_VCAN", "VIRTUAL_IN_PROCESS", "RigConfig", "bus_note", "choose_bus"]

IN_PROCESS_BUSES = ("vbus", "virtual")
NO_VCAN = ("no SocketCAN vcan0: running plant, unit(s) and recorder in one process over the project's in-process "
           "bus (vbus: frames routed by id)")
VIRTUAL_IN_PROCESS = "python-can's virtual bus is in-process only: running plant, unit(s) and recorder in one process"


def choose_bus(interface, channel) -> tuple[str, str]:
    """(interface, channel): as given; else socketcan vcan0 if it exists; else a fresh vbus channel."""
    if interface is None:
        interface = "socketcan" if channel or os.path.exists("/sys/class/net/vcan0") else "vbus"
    if channel is None:
        channel = "vcan0" if interface == "socketcan" else f"rig-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    return interface, channel


def bus_note(cfg: "RigConfig", chosen: bool) -> str:
    """How the rig will run on ``cfg.bus``; ``chosen``: the interface was picked by :func:`choose_bus`."""
    if cfg.bus[0] in IN_PROCESS_BUSES:
        return NO_VCAN if chosen else (VIRTUAL_IN_PROCESS if cfg.bus[0] == "virtual" else
                                       "the project's vbus is in-process only: one process")
    return "plant, unit(s) and recorder in one process" if cfg.in_process else \
        "plant-sim and local-unit as separate processes"


def _seconds(name: str, v, zero_is_none: bool = False):
    """``v`` as seconds > 0 (None stays None; 0 too if ``zero_is_none``), else ValueError naming ``name``."""
    if v is None or (zero_is_none and v == 0):
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise ValueError(f"rig: {name}: expected seconds > 0, found {v!r}")
    return float(v)


@dataclass(frozen=True)
class RigConfig:
    """How to run the rig (plain values).

    Parameters
    ----------
    steps : int
        Samples to run (>= 1).
    bus : (str, str)
        python-can (interface, channel), e.g. from :func:`choose_bus`.
    setpoint : float
        The set-point from sample 0.
    inprocess : bool
        Threads of this process even on SocketCAN (``vbus`` and ``virtual`` always run in process).
    period_s : float or None
        Real time, one SYNC every ``period_s``; None (or 0): lockstep.
    log : str or None
        A ``can.Logger`` file for every frame on the bus.
    timeout_s : float or None
        Give up after this long (None: from ``steps`` and ``period_s``).
    workdir : str or None
        Where the gain-set file for the child processes goes (a temporary directory inside it).
    zenoh : (str or None, int or None) or None
        (config path, port) of every unit's Zenoh link, e.g. (None, None) for the default
        arrangement; None (the default): the units run without it.
    pushes : tuple of (int, dict)
        (sample, gain-set document): staged over Zenoh so that sample is the first computed with it.
    setpoints : tuple of (int, float)
        (sample, y0): the set-point from that sample on, over Zenoh.
    key_file : str or None
        The units' HMAC key, which also signs ``pushes``; None: the default key file
        (:func:`fieldbus.keyfile.ensure_default_key` makes it if there is none).
    loops : int
        Loops on the bus (1..127): nodes ``node .. node + loops - 1`` of the design's node.
    response_deadline_s : float or None
        A DAC later than this after its SYNC is a deadline miss (besides one after the next SYNC).
    bitrate : int
        Bus bit rate for the load figure (:mod:`supervisor.busload`).
    rt_priority : int or None
        SCHED_FIFO priority (1..99) for the loop threads or processes, where the OS allows it.
    firmware : str or None
        An M0 image (``unit.elf``) to run as the unit, in QEMU (:mod:`supervisor.firmware_rig`):
        one loop, in process; the report gains ``firmware`` (:func:`~supervisor.firmware_rig.footprint`).
    plant : str or None
        A model file (``supervisor.model_file.load_toml``, any dead time) the plant node simulates
        instead of the design's model: a model-mismatch bench. Its dt must be the design's. The
        exactness check simulates the design on this plant.
    slip : bool
        Real time: after a stall the plant node moves its SYNC grid instead of sending the SYNCs
        it owes back to back (:meth:`plant_sim.node.PlantNode.realtime`; in-process runs).
    dispatcher : bool
        In-process runs: one thread serves every unit (:func:`local_unit.node.serve`) instead of
        one thread per unit (fewer hand-offs of the interpreter lock per sample).
    """

    steps: int
    bus: tuple
    setpoint: float = 1.0
    inprocess: bool = False
    period_s: float | None = None
    log: str | None = None
    timeout_s: float | None = None
    workdir: str | None = None
    zenoh: tuple | None = None
    pushes: tuple = ()
    setpoints: tuple = ()
    key_file: str | None = None
    loops: int = 1
    response_deadline_s: float | None = None
    bitrate: int = busload.DEFAULT_BITRATE
    rt_priority: int | None = None
    firmware: str | None = None
    plant: str | None = None
    slip: bool = False
    dispatcher: bool = False

    def __post_init__(self):
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 1:
            raise ValueError(f"rig: steps: expected an integer >= 1, found {self.steps!r}")
        if isinstance(self.loops, bool) or not isinstance(self.loops, int) or not 1 <= self.loops <= 127:
            raise ValueError(f"rig: loops: expected an integer 1..127, found {self.loops!r}")
        if self.rt_priority is not None and not (isinstance(self.rt_priority, int) and 1 <= self.rt_priority <= 99):
            raise ValueError(f"rig: real-time priority: expected an integer 1..99, found {self.rt_priority!r}")
        object.__setattr__(self, "period_s", _seconds("period", self.period_s, zero_is_none=True))
        object.__setattr__(self, "timeout_s", _seconds("timeout", self.timeout_s))
        object.__setattr__(self, "response_deadline_s", _seconds("deadline", self.response_deadline_s))
        if self.firmware is not None and self.loops != 1:
            raise ValueError(f"rig: --firmware runs one unit in QEMU: expected --loops 1, found {self.loops}")
        if (self.pushes or self.setpoints) and self.zenoh is None:
            raise ValueError("rig: live changes (pushes, set-points) need the Zenoh link (drop --no-zenoh)")
        object.__setattr__(self, "bus", tuple(self.bus))
        object.__setattr__(self, "pushes", tuple(tuple(p) for p in self.pushes))
        object.__setattr__(self, "setpoints", tuple(tuple(s) for s in self.setpoints))

    @property
    def in_process(self) -> bool:
        return self.inprocess or self.bus[0] in IN_PROCESS_BUSES or self.firmware is not None

    @property
    def deadline_s(self) -> float:
        return self.timeout_s or max(60.0, 5.0 * self.steps * (self.period_s or 0.05))
