"""supervisor.firmware_rig: an image that is not an ARM ELF, and a QEMU that does not start, are one-line errors."""
import subprocess
import sys
from pathlib import Path

import can
import pytest

from loophelpers import paper_gainset
from supervisor import firmware_rig
from supervisor.cli import main
from supervisor.firmware_rig import FirmwareError, FirmwareUnit, check_elf, elf_problem


def _elf32_le(machine: int) -> bytes:
    """An ELF header of a 32-bit little-endian file for ``machine`` (the fields the check reads, then zeros)."""
    return b"\x7fELF" + bytes((1, 1, 1)) + bytes(9) + (2).to_bytes(2, "little") + machine.to_bytes(2, "little")


@pytest.mark.parametrize("content, found", [
    (b"hello\n", r"found no ELF header \(its first bytes are b'hello\\n'\)"),
    (b"\xff\xfe\x00garbage", r"found no ELF header \(its first bytes are b'\\xff\\xfe\\x00garba'\)"),
    (b"", r"found no ELF header \(its first bytes are b''\)"),
    (b"\x7fELF" + bytes((2, 1)) + bytes(14), "found an ELF that is not 32-bit little-endian"),
    (_elf32_le(3), r"found an ELF for machine 3, not ARM \(40\)"),
])
def test_a_file_that_is_not_an_arm_elf_is_refused_before_qemu_starts(tmp_path, content, found):
    path = tmp_path / "image.elf"
    path.write_bytes(content)
    with pytest.raises(FirmwareError, match=r"^--firmware: expected an ARM ELF image .*" + found + f" in {path}$"):
        check_elf(path)


def test_the_header_of_a_32_bit_arm_elf_passes():
    assert elf_problem(_elf32_le(40)) is None
    built = Path(__file__).resolve().parent.parent / "firmware" / "build" / "unit-m0.elf"
    if built.is_file():
        assert elf_problem(built.read_bytes()[:20]) is None


def test_bench_with_a_text_file_as_firmware_is_one_error_line_and_exit_2(tmp_path, capsys):
    path = tmp_path / "notes.txt"
    path.write_text("not an image\n")
    assert main(["bench", "--firmware", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == (f"error: --firmware: expected an ARM ELF image (firmware/build/unit-m0.elf), found no ELF "
                       f"header (its first bytes are b'not an i') in {path}")
    assert not any("Traceback" in line for line in err)


def test_a_qemu_that_does_not_start_is_a_firmware_error_of_one_line(monkeypatch):
    fwharness, _ = firmware_rig._tools()

    def refuse(elf):
        raise fwharness.FirmwareError("qemu-system-arm did not start its serial server: qemu: fatal: bad image\n"
                                      "second line")
    monkeypatch.setattr(fwharness, "start_qemu_tcp", refuse)
    with pytest.raises(FirmwareError, match=r"^--firmware: x.elf: the unit in QEMU did not start: qemu-system-arm "
                                            r"did not start its serial server: qemu: fatal: bad image"):
        with FirmwareUnit("x.elf", ("vbus", "fw-test"), paper_gainset()):
            pass


def test_an_slcan_bus_that_cannot_be_written_is_a_firmware_error_and_qemu_is_stopped(monkeypatch):
    fwharness, _ = firmware_rig._tools()
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    monkeypatch.setattr(fwharness, "start_qemu_tcp", lambda elf: (proc, 1))

    def bus(**kw):
        raise can.CanOperationError("Could not write to serial device")
    monkeypatch.setattr(firmware_rig.can, "Bus", bus)
    try:
        with pytest.raises(FirmwareError, match="the unit in QEMU did not start: Could not write to serial device"):
            with FirmwareUnit("x.elf", ("vbus", "fw-test"), paper_gainset()):
                pass
        assert proc.poll() is not None              # the process "QEMU" was ended with the failed start
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
