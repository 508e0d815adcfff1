"""The rig's unit as firmware: ``unit.elf`` in QEMU's ``microbit``, on the rig's bus through SLCAN.

``supervisor bench --firmware ELF`` and ``supervisor demo --firmware ELF`` run the rig
(:mod:`supervisor.rig`) with this in place of the Python unit. :class:`FirmwareUnit` starts
``qemu-system-arm -M microbit`` with the nRF51 UART on a TCP server
(``firmware/tools/fwharness.py``: ``start_qemu_tcp``), opens it as python-can's ``slcan``
bus (``socket://127.0.0.1:PORT``), waits for the unit's boot-up heartbeat (which tells its
node id) and joins the two buses in this process the way ``can.bridge`` does: a
:class:`can.Notifier` with a :class:`can.RedirectReader` each way, the rig side filtered to
what the unit reads (SYNC, its ADC frame, its SDO requests). The unit starts with no gain
set: the design's set and the run's set-point go down over CAN (:mod:`supervisor.gateway`,
:mod:`contract.sdo`) before the plant starts; with Zenoh, the gateway then serves the
unit's Zenoh link as a Python unit would. :func:`footprint` is the ``firmware`` entry of the
rig's report.
"""
from __future__ import annotations

import contextlib
import sys
import threading
import time
from pathlib import Path

import can

from contract import frames as fr, sdo
from fieldbus.can_bus import id_filters, open_bus
from .gateway import ChipProxy, Gateway, GatewayLink, start_set

TOOLS = Path(__file__).resolve().parent.parent / "firmware" / "tools"
BOOT_TIMEOUT_S = 20.0          # QEMU start, the SLCAN open, the boot-up heartbeat
SLCAN_BITRATE = 500000


def _tools():
    """``fwharness`` and ``size`` of ``firmware/tools`` (they are scripts there, not a package)."""
    if str(TOOLS) not in sys.path:
        sys.path.insert(0, str(TOOLS))
    import fwharness
    import size
    return fwharness, size


class FirmwareError(RuntimeError):
    """The firmware unit did not start or did not take its start set."""


EM_ARM = 40                    # the ELF header's e_machine of a 32-bit ARM image


def elf_problem(head: bytes) -> str | None:
    """What keeps the first bytes ``head`` of a file from being a 32-bit little-endian ARM ELF, or None."""
    if head[:4] != b"\x7fELF":
        return f"no ELF header (its first bytes are {head[:8]!r})"
    if len(head) < 20 or head[4] != 1 or head[5] != 1:
        return "an ELF that is not 32-bit little-endian"
    machine = int.from_bytes(head[18:20], "little")
    return None if machine == EM_ARM else f"an ELF for machine {machine}, not ARM ({EM_ARM})"


def check_elf(path) -> Path:
    """``path`` as an existing 32-bit ARM ELF file, and the tools to run it on PATH; else :class:`FirmwareError`.

    The header is checked here, before QEMU starts: QEMU given another file fails only once
    the rig's SLCAN bus writes to it.
    """
    fwharness, _ = _tools()
    p = Path(path)
    if not p.is_file():
        raise FirmwareError(f"--firmware: expected an M0 image (make -C firmware: firmware/build/unit-m0.elf), "
                            f"found no file {path}")
    try:
        with open(p, "rb") as fh:
            problem = elf_problem(fh.read(20))
    except OSError as exc:
        raise FirmwareError(f"--firmware: expected a readable M0 image, found {path}: {exc.strerror}") from None
    if problem:
        raise FirmwareError(f"--firmware: expected an ARM ELF image (firmware/build/unit-m0.elf), found {problem} "
                            f"in {path}")
    gone = fwharness.missing(("qemu-system-arm",))
    if gone:
        raise FirmwareError("--firmware: expected qemu-system-arm on PATH (scripts/install.sh --apt), found none")
    return p


def footprint(elf) -> dict:
    """``{elf, flash_bytes, ram_bytes, ...}``: the unit core's flash and RAM (``make size``: no CAN link).

    The core is ``core.elf`` beside ``elf`` (the same build; a symbolic link such as
    ``build/unit-m0.elf`` is followed first); without it, the image itself is measured (with its
    SLCAN link). ``with_link`` holds the image's own figures.
    """
    _, size = _tools()
    given, elf = str(elf), Path(elf).resolve()   # build/unit-m0.elf links to build/m0/unit.elf, beside its map, core

    def measure(image: Path) -> dict:
        objs = [Path(line[5:]) for line in image.with_suffix(".map").read_text().splitlines()
                if line.startswith("LOAD ") and line.endswith(".o")]       # relative: to make's -C firmware
        objs = [o for o in objs if not o.is_absolute() or o.is_file()]     # not the link's -flto temporaries
        return size.measure(image, [str(o if o.is_absolute() else TOOLS.parent / o) for o in objs],
                            "arm-none-eabi-size", "arm-none-eabi-objdump")

    out = {"elf": given}
    try:
        unit = measure(elf)
        core_elf = elf.with_name("core.elf")
        core = measure(core_elf) if core_elf.is_file() and core_elf != elf else unit
    except (OSError, size.SizeError) as exc:
        return dict(out, flash_bytes=None, ram_bytes=None, error=str(exc)[:200])
    out.update(flash_bytes=core["flash"], ram_bytes=core["ram"], measured=core["image"],
               with_link={"flash_bytes": unit["flash"], "ram_bytes": unit["ram"]})
    return out


class FirmwareUnit:
    """One firmware unit in QEMU, bridged to ``bus_cfg``, started with ``gs`` and ``setpoint`` (a context manager).

    Parameters
    ----------
    elf : path
    bus_cfg : (str, str)
        The rig's python-can (interface, channel).
    gs : contract.gainset.GainSet
        The set it starts with (downloaded over CAN).
    setpoint : float
    zenoh : (config path, port) or None
        With it, a :class:`~local_unit.zenoh_link.ZenohLink` serves the unit through the gateway.
    key : bytes or None
        The link's HMAC key.
    """

    def __init__(self, elf, bus_cfg, gs, setpoint: float = 0.0, *, zenoh=None, key=None, allow_unsigned=False):
        self.elf, self.bus_cfg, self.gs, self.setpoint = Path(elf), tuple(bus_cfg), gs, float(setpoint)
        self.zenoh, self.key, self.allow_unsigned = zenoh, key, allow_unsigned
        self.proxy = ChipProxy(gs, setpoint=setpoint)
        self._stack = contextlib.ExitStack()
        self._stop = threading.Event()
        self.link = None

    def __enter__(self):
        fwharness, _ = _tools()
        try:
            self._start()
        except (OSError, can.CanError, fwharness.FirmwareError) as exc:     # QEMU, its serial port, the SLCAN bus
            self._stack.close()
            raise FirmwareError(f"--firmware: {self.elf}: the unit in QEMU did not start: {exc}") from exc
        except BaseException:
            self._stack.close()
            raise
        return self

    def __exit__(self, *exc):
        self._stack.close()

    def _start(self) -> None:
        fwharness, _ = _tools()
        st = self._stack
        proc, port = fwharness.start_qemu_tcp(self.elf)
        st.callback(fwharness.stop, proc)
        chip = can.Bus(interface="slcan", channel=f"socket://127.0.0.1:{port}", bitrate=SLCAN_BITRATE,
                       sleep_after_open=0)
        st.callback(chip.shutdown)
        node = self._boot(chip)
        if node != self.gs.node:
            raise FirmwareError(f"--firmware: {self.elf} is node {node} (its boot-up heartbeat), the design is for "
                                f"node {self.gs.node}: design with --node {node} or build the image with "
                                f"UNIT_NODE={self.gs.node}")
        rig_side = st.enter_context(open_bus(*self.bus_cfg, can_filters=id_filters(
            fr.SYNC_ID, fr.ADC_BASE + node, sdo.REQUEST_BASE + node)))
        for a, b in ((rig_side, chip), (chip, rig_side)):
            notifier = can.Notifier(a, [can.RedirectReader(b)], timeout=0.05)
            st.callback(notifier.stop)
        gw_bus = st.enter_context(open_bus(*self.bus_cfg))
        self.gateway = Gateway(gw_bus, self.proxy)
        thread = threading.Thread(target=self.gateway.run, args=(self._stop,), name=f"gateway-{node}", daemon=True)
        thread.start()
        st.callback(thread.join, 2.0)
        st.callback(self._stop.set)
        start_set(self.proxy)
        if self.zenoh is not None:
            from fieldbus.zenoh_session import open_session
            session = st.enter_context(open_session(*self.zenoh))
            self.link = st.enter_context(GatewayLink(self.proxy, session, key=self.key,
                                                     allow_unsigned=self.allow_unsigned))

    @staticmethod
    def _boot(chip) -> int:
        """The node id of the unit's boot-up heartbeat (QEMU sends it when the SLCAN channel opened)."""
        deadline = time.monotonic() + BOOT_TIMEOUT_S
        while time.monotonic() < deadline:
            msg = chip.recv(0.2)
            if msg is not None and fr.HEARTBEAT_BASE < msg.arbitration_id <= fr.HEARTBEAT_BASE + fr.NODE_MAX \
                    and bytes(msg.data) == bytes((fr.NMT_BOOTUP,)):
                return msg.arbitration_id - fr.HEARTBEAT_BASE
        raise FirmwareError(f"--firmware: no boot-up heartbeat from the unit within {BOOT_TIMEOUT_S:g} s")


def units(stack, gainsets: dict, cfg, stop, policy) -> tuple[list, callable]:
    """:func:`supervisor.rig_nodes.run_inprocess`'s ``units`` for ``cfg.firmware``: one QEMU unit (one loop).

    Its Zenoh link (``cfg.zenoh``) is the gateway's, with the run's key. No thread of the
    rig's runs the unit: QEMU does; its fault counters stay on the chip (``{}``).
    """
    from fieldbus.keyfile import read_key_file
    if len(gainsets) != 1:
        raise FirmwareError(f"--firmware: expected one loop (one unit in QEMU), found {len(gainsets)}")
    key = read_key_file(cfg.key_file) if cfg.zenoh is not None and cfg.key_file else None
    for gs in gainsets.values():
        stack.enter_context(FirmwareUnit(cfg.firmware, cfg.bus, gs, cfg.setpoint, zenoh=cfg.zenoh, key=key))
    return [], lambda: {n: {} for n in gainsets}
