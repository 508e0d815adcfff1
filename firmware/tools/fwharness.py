"""Drive the firmware from Python: build it, load the host library with ctypes, run the M0 images in QEMU.

Used by ``tests/test_firmware*.py`` and ``bench/bench_firmware.py`` (they put this folder on
``sys.path``). The ctypes structs mirror ``firmware/include/*.h`` field for field; ``Lib``
checks their sizes against the compiled library (``fw_sizeof``) before anything runs.
"""
from __future__ import annotations

import ctypes as ct
import os
import shutil
import subprocess
from pathlib import Path

FIRMWARE = Path(__file__).resolve().parent.parent
HOST_TOOLS = ("make", "gcc")
M0_TOOLS = ("make", "arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-nm", "qemu-system-arm")
QEMU = ("qemu-system-arm", "-M", "microbit", "-display", "none", "-monitor", "none",
        "-semihosting-config", "enable=on,target=native")


class FirmwareError(RuntimeError):
    """A build or an emulator run that did not do what was asked."""


def missing(tools=M0_TOOLS) -> list[str]:
    """The tools of ``tools`` not on PATH."""
    return [t for t in tools if shutil.which(t) is None]


def build_dir(n_max: int = 4, build: str | os.PathLike | None = None) -> Path:
    """Where ``make`` puts its output for ``n_max`` (the Makefile's default rule), or ``build``."""
    if build is not None:
        return Path(build)
    return FIRMWARE / ("build" if n_max == 4 else f"build/n{n_max}")


def make(*targets: str, n_max: int = 4, build=None, timeout: float = 300, **variables) -> str:
    """Run ``make -C firmware TARGETS N_MAX=.. [BUILD=..] [VAR=..]``; its stdout, or FirmwareError."""
    argv = ["make", "-s", "-C", str(FIRMWARE), *targets, f"N_MAX={n_max}"]
    if build is not None:
        argv.append(f"BUILD={Path(build).resolve()}")
    argv += [f"{k}={v}" for k, v in variables.items()]
    res = subprocess.run(argv, capture_output=True, text=True, timeout=timeout)
    if res.returncode:
        raise FirmwareError(f"{' '.join(argv)} failed ({res.returncode}):\n{res.stdout}{res.stderr}")
    return res.stdout


# -- ctypes mirror of the headers ---------------------------------------------------------------

APP_FAULTS = 14          # app.h: APP_FAULTS (local_unit/faults.py: Fault)
APP_OUT_MAX = 3         # app.h: frames one call writes at most


def _structs(n: int, stage_max: int, ack_max: int) -> dict:
    i32, u8, u16, u32, u64 = ct.c_int32, ct.c_uint8, ct.c_uint16, ct.c_uint32, ct.c_uint64

    class Gainset(ct.Structure):        # the gain-set image's layout (gainset.h); q: B, C, F, K, A packed for n
        _fields_ = [(k, u8) for k in ("format", "flags")] + [("apply_at", u16)] + \
                   [(k, u8) for k in ("node", "n", "sA", "sB", "sC", "sF", "sK", "sX", "sU", "adc_bits", "dac_bits",
                                      "reserved")] + \
                   [("version", u64)] + [(k, i32) for k in ("adc_zero", "dac_zero", "u_min", "u_max", "u_safe")] + \
                   [("q", i32 * (n * n + 4 * n + 1))]

    class Loop(ct.Structure):
        _fields_ = [("gs", ct.POINTER(Gainset)), ("xhat", i32 * n), ("x0", i32 * n), ("u_q", i32),
                    ("dac_prev", i32), ("y0_q", i32), ("u_min_q", i32), ("u_max_q", i32)]

    class Frame(ct.Structure):
        _fields_ = [("faults", u32), ("sample", u16), ("value", u16), ("version", u16), ("code", u16)] + \
                   [(k, u8) for k in ("kind", "node", "counter", "status", "state", "reg", "mode")]

    class CanFrame(ct.Structure):
        _fields_ = [("id", u32), ("len", u8), ("_pad", u8 * 3), ("data", u8 * 8)]     # data on a word boundary

        def __init__(self, id=0, len=0, data=None):       # positional as (id, len, data), the pad skipped
            super().__init__(id=id, len=len)
            if data is not None:
                self.data = data

    class E2eRx(ct.Structure):
        _fields_ = [("lost", u32), ("data_id", u16), ("max_delta", u8), ("last", u8)]

    class Slcan(ct.Structure):
        _fields_ = [("line", ct.c_char * 30), ("len", u8), ("overflow", u8), ("open", u8), ("bitrate", u8)]

    class ItemValue(ct.Union):
        _fields_ = [("gs", ct.POINTER(Gainset)), ("y0_q16", ct.c_int64)]

    class Item(ct.Structure):
        _fields_ = [("v", ItemValue), ("apply_at", u32), ("kind", u8), ("has_apply_at", u8)]

    class Ack(ct.Structure):
        _fields_ = [("value", ct.c_int64), ("sample", u32), ("kind", u8), ("reason", u8)]

    class App(ct.Structure):
        _fields_ = [(k, u8) for k in ("node", "fault_limit", "consecutive", "mode", "is_open", "started",
                                      "taken", "resync_run", "dac_counter", "n_stage", "ack_out", "ack_in",
                                      "adc_last")] + \
                   [("resync_s16", u16), ("open_sample", u32), ("last_sample", u32), ("y0_q16", ct.c_int64),
                    ("adc_sample", u32), ("rejected_seen", i32), ("ack_dropped", i32), ("faults", i32 * APP_FAULTS),
                    ("loop", Loop), ("stage", Item * stage_max), ("ack", Ack * ack_max),
                    ("buf", Gainset * 2)]

    return {"Gainset": Gainset, "Loop": Loop, "Frame": Frame, "CanFrame": CanFrame, "E2eRx": E2eRx,
            "Slcan": Slcan, "App": App, "Item": Item, "Ack": Ack}


_SIZE_ORDER = ("Gainset", "Loop", "Frame", "CanFrame", "E2eRx", "Slcan", "App", "Item", "Ack")
_SIGNATURES = {
    "fx_sat32": (ct.c_int32, [ct.c_int64]),
    "fx_add64": (ct.c_int64, [ct.c_int64, ct.c_int64]),
    "fx_sub64": (ct.c_int64, [ct.c_int64, ct.c_int64]),
    "fx_mul": (ct.c_int64, [ct.c_int32, ct.c_int32]),
    "fx_mac": (ct.c_int64, [ct.c_int64, ct.c_int32, ct.c_int32]),
    "fx_msub": (ct.c_int64, [ct.c_int64, ct.c_int32, ct.c_int32]),
    "fx_rshift_round": (ct.c_int64, [ct.c_int64, ct.c_int]),
    "fx_align": (ct.c_int64, [ct.c_int64, ct.c_int, ct.c_int]),
    "fx_clamp": (ct.c_int64, [ct.c_int64, ct.c_int64, ct.c_int64]),
    "loop_init": (ct.c_int, ["Loop*", "Gainset*", ct.c_int]),
    "loop_reset": (None, ["Loop*", ct.c_int32]),
    "loop_hold": (None, ["Loop*", ct.c_int32]),
    "loop_set_setpoint": (None, ["Loop*", ct.c_int64]),
    "loop_load_setpoint": (None, ["Loop*", ct.c_int64]),
    "loop_resume": (None, ["Loop*", ct.c_int32]),
    "loop_switch": (ct.c_int, ["Loop*", "Gainset*"]),
    "loop_apply": (None, ["Loop*", "Gainset*"]),
    "loop_coast": (None, ["Loop*"]),
    "loop_step": (ct.c_int32, ["Loop*", ct.c_int32]),
    "e2e_crc8": (ct.c_uint8, [ct.c_char_p, ct.c_size_t, ct.c_uint8]),
    "e2e_frame_crc": (ct.c_uint8, [ct.c_uint16, ct.c_char_p, ct.c_size_t]),
    "e2e_protect": (None, [ct.c_uint16, ct.c_char_p, ct.c_size_t, ct.c_uint8]),
    "e2e_rx_init": (ct.c_int, ["E2eRx*", ct.c_uint16, ct.c_uint8]),
    "e2e_rx_check": (ct.c_int, ["E2eRx*", ct.c_char_p, ct.c_size_t]),
    "frames_data_id": (ct.c_uint16, [ct.c_uint32]),
    "frames_kind_of": (ct.c_int, [ct.c_uint32, ct.POINTER(ct.c_uint8)]),
    "frames_encode": (ct.c_int, ["Frame*", "CanFrame*"]),
    "frames_decode": (ct.c_int, [ct.c_uint32, ct.c_char_p, ct.c_size_t, ct.c_int, "Frame*"]),
    "slcan_init": (None, ["Slcan*"]),
    "slcan_feed": (ct.c_int, ["Slcan*", ct.c_uint8, "CanFrame*", ct.c_char_p]),
    "slcan_format": (ct.c_size_t, ["CanFrame*", ct.c_char_p]),
    "app_init": (ct.c_int, ["App*", ct.c_uint8, "Gainset*", ct.c_int64, ct.c_uint8]),
    "app_staging": ("Gainset*", ["App*"]),
    "app_stage": (ct.c_int, ["App*", "Gainset*", ct.c_uint32, ct.c_int]),
    "app_stage_setpoint": (ct.c_int, ["App*", ct.c_int64, ct.c_uint32, ct.c_int]),
    "app_on_frame": (ct.c_int, ["App*", "CanFrame*", "CanFrame*"]),
    "app_expire": (ct.c_int, ["App*", "CanFrame*"]),
    "app_take_ack": (ct.c_int, ["App*", "Ack*"]),
    "app_count": (None, ["App*", ct.c_int]),
    "app_heartbeat": (None, ["App*", ct.c_int, "CanFrame*"]),
    "fw_n_max": (ct.c_int, []),
    "fw_option": (ct.c_int, [ct.c_int]),
    "fw_sizeof": (ct.c_size_t, [ct.c_int]),
}


class Lib:
    """The host build (``libunit.so``) with typed functions and its structs (``lib.Gainset`` ...)."""

    def __init__(self, path):
        self.path = Path(path)
        self.dll = ct.CDLL(str(self.path))
        self.dll.fw_n_max.restype = ct.c_int
        self.n_max = self.dll.fw_n_max()
        self.dll.fw_option.restype, self.dll.fw_option.argtypes = ct.c_int, [ct.c_int]
        self.stage_max, self.ack_max = self.dll.fw_option(0), self.dll.fw_option(1)
        self.__dict__.update(_structs(self.n_max, self.stage_max, self.ack_max))
        self.dll.fw_sizeof.restype, self.dll.fw_sizeof.argtypes = ct.c_size_t, [ct.c_int]
        for i, name in enumerate(_SIZE_ORDER):
            want, have = self.dll.fw_sizeof(i), ct.sizeof(getattr(self, name))
            if want != have:
                raise FirmwareError(f"{self.path}: struct {name}: expected {want} bytes as compiled, "
                                    f"the ctypes mirror has {have}")
        for name, (res, args) in _SIGNATURES.items():
            fn = getattr(self.dll, name)
            fn.restype = self._type(res)
            fn.argtypes = [self._type(a) for a in args]
            setattr(self, name, fn)

    def _type(self, t):
        if isinstance(t, str):
            return ct.POINTER(getattr(self, t.rstrip("*")))
        return t

    def gainset(self, gs) -> ct.Structure:
        """A ``gainset_t`` holding what ``contract.gainset.GainSet`` ``gs`` holds for the loop."""
        if gs.n > self.n_max:
            raise FirmwareError(f"gain set of order {gs.n}: this library holds at most N_MAX = {self.n_max}")
        c = self.Gainset()
        for name in ("version", "adc_zero", "dac_zero", "u_min", "u_max", "u_safe", "node", "n", "sA", "sB",
                     "sC", "sF", "sK", "sX", "sU", "adc_bits", "dac_bits"):
            setattr(c, name, getattr(gs, name))
        for i, v in enumerate(v for name in ("B", "C", "F", "K", "A") for v in getattr(gs, name)):
            c.q[i] = v
        return c


def load(n_max: int = 4, build=None) -> Lib:
    """Build (incrementally) and load the host library for ``n_max``."""
    make("host", n_max=n_max, build=build)
    return Lib(build_dir(n_max, build) / "libunit.so")


# -- the selftest.h line protocol ---------------------------------------------------------------

def gainset_line(slot: int, gs) -> str:
    """The ``G`` command that stages ``gs`` (a contract GainSet) in ``slot``."""
    head = [slot, gs.node, gs.n, gs.sA, gs.sB, gs.sC, gs.sF, gs.sK, gs.sX, gs.sU, gs.adc_bits, gs.dac_bits,
            gs.adc_zero, gs.dac_zero, gs.u_min, gs.u_max, gs.u_safe, gs.version]
    return "G " + " ".join(str(int(v)) for v in [*head, *gs.A, *gs.B, *gs.C, *gs.F, *gs.K])


def run_selftest(argv: list[str], script: str, timeout: float = 60) -> list[str]:
    """Feed ``script`` to a selftest image (host argv, or a QEMU command line); its reply lines.

    The first line must be ``ready`` and the run must end with exit status 0 (``X 0``)."""
    try:
        res = subprocess.run(argv, input=script.encode(), capture_output=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        raise FirmwareError(f"{argv[0]}: no exit within {timeout} s; output so far: {exc.stdout!r}"[:400]) from None
    lines = res.stdout.decode(errors="replace").splitlines()
    if res.returncode or not lines or lines[0] != "ready":
        raise FirmwareError(f"{' '.join(argv)}: expected 'ready' and exit 0, found exit {res.returncode}, "
                            f"output {res.stdout[:200]!r}, stderr {res.stderr.decode(errors='replace')[:2000]}")
    return lines[1:]


def qemu_argv(elf, *extra: str, serial: str = "stdio") -> list[str]:
    """The QEMU command line that runs ``elf`` on the microbit with its UART on ``serial``."""
    return [*QEMU, "-serial", serial, *extra, "-kernel", str(elf)]


def asan_env(*paths) -> dict:
    """The environment for a Python that loads an ASan/UBSan build (``build/asan/libunit.so``).

    The ASan runtime must come first (``LD_PRELOAD``), and Python must allocate with ``malloc``
    (``PYTHONMALLOC``) so that its objects, the ctypes structs among them, get red zones; leaks
    are not checked (the interpreter's are not ours); any finding aborts. ``paths`` go first on
    ``PYTHONPATH``, after the project."""
    runtime = subprocess.run(["gcc", "-print-file-name=libasan.so"], capture_output=True, text=True,
                             check=True).stdout.strip()
    env = dict(os.environ, LD_PRELOAD=runtime, PYTHONMALLOC="malloc",
               ASAN_OPTIONS="detect_leaks=0:abort_on_error=1",
               UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1")
    env["PYTHONPATH"] = os.pathsep.join([*map(str, paths), str(FIRMWARE.parent), env.get("PYTHONPATH", "")])
    return env


def need(tools=M0_TOOLS) -> None:
    """In a test: skip when a tool is missing, or fail when the environment variable CI is set."""
    import pytest
    gone = missing(tools)
    if gone:
        msg = f"firmware toolchain missing: {', '.join(gone)} (scripts/install.sh --apt installs it)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)


def _free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_qemu_tcp(elf, attempts: int = 5, timeout: float = 20.0):
    """QEMU running ``elf`` with its UART on a TCP server at 127.0.0.1:PORT; (process, port).

    QEMU waits for the one client before it starts the guest, and says so on stderr: that
    line is the readiness signal (no sleep). A port taken in between is retried on another.
    ``nodelay=on``: QEMU writes the UART a byte at a time; with Nagle's algorithm each frame's
    bytes after the first waited for the client's delayed ACK (some 40 ms per frame)."""
    import selectors
    import time
    for _ in range(attempts):
        port = _free_port()
        proc = subprocess.Popen(qemu_argv(elf, serial=f"tcp:127.0.0.1:{port},server=on,wait=on,nodelay=on"),
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        sel = selectors.DefaultSelector()
        sel.register(proc.stderr, selectors.EVENT_READ)
        deadline, text = time.monotonic() + timeout, b""
        while time.monotonic() < deadline and b"\n" not in text:
            if sel.select(timeout=max(0.0, deadline - time.monotonic())):
                chunk = os.read(proc.stderr.fileno(), 4096)
                if not chunk:
                    break
                text += chunk
        sel.close()
        if b"waiting for connection" in text:
            return proc, port
        stop(proc)
        if b"in use" not in text:
            raise FirmwareError(f"qemu-system-arm did not start its serial server: {text.decode(errors='replace')}")
    raise FirmwareError(f"no free port for QEMU's serial server after {attempts} attempts")


def stop(proc, timeout: float = 10.0) -> None:
    """End a process this module started (by its own handle) and reap it."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    for stream in (proc.stdout, proc.stderr):
        if stream:
            stream.close()
