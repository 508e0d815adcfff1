"""contract.gainset_image: the binary image of a gain set, its CRC-32, its checks, the generated C header."""
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import pytest

from contract import gainset, gainset_image as gi
from contract.errors import GainSetError
from contract.reasons import Reason
from loophelpers import paper_doc, paper_gainset

ROOT = Path(__file__).resolve().parent.parent


def test_image_of_the_paper_set_decodes_to_its_integers():
    gs = paper_gainset("r02")
    fields = gi.decode(gi.encode(gs, apply_at=30))
    for f in gi.LAYOUT:
        if f.member:
            assert fields[f.name] == getattr(gs, f.name), f.name
    assert fields["apply_at"] == 30 and fields["format"] == gi.FORMAT


def test_image_size_counts_every_coefficient_of_order_n():
    # header: 3 receiver fields (4 B), 11 bytes, a reserved byte, the version (8 B), 5 int32; then
    # n^2 + 3n + n + 1 int32; the CRC
    for n in range(gi.N_MAX + 1):
        assert gi.size(n) == 4 + 11 + 1 + 8 + 20 + 4 * (n * n + 3 * n + n + 1) + 4
    assert len(gi.encode(paper_gainset())) == gi.size(3)


def test_crc32_is_zlibs_over_every_byte_before_it():
    image = gi.encode(paper_gainset())
    assert struct.unpack("<I", image[-4:])[0] == zlib.crc32(image[:-4])
    assert zlib.crc32(b"123456789") == 0xCBF43926        # the CRC-32 check value


def test_apply_at_travels_mod_65536_and_none_clears_its_flag():
    gs = paper_gainset()
    assert gi.decode(gi.encode(gs, apply_at=65536 + 7))["apply_at"] == 7
    image = gi.encode(gs)
    assert image[1] == 0 and gi.decode(image)["apply_at"] is None


def test_a_flipped_bit_anywhere_is_a_checksum_refusal():
    image = gi.encode(paper_gainset())
    for i in range(len(image)):
        bad = bytearray(image)
        bad[i] ^= 0x10
        with pytest.raises(GainSetError, match="CRC-32") as exc:
            gi.decode(bytes(bad))
        assert exc.value.reason is Reason.CHECKSUM


def _resealed(image: bytes, **changes) -> bytes:
    """``image`` with bytes changed (offset -> value) and its CRC made right again."""
    b = bytearray(image[:-4])
    for at, v in changes.items():
        b[int(at[1:])] = v
    return bytes(b) + struct.pack("<I", zlib.crc32(b))


def test_another_format_or_a_reserved_flag_is_malformed():
    image = gi.encode(paper_gainset())
    for bad in (_resealed(image, o0=1), _resealed(image, o0=3), _resealed(image, o1=0x02)):   # 1: the old format
        with pytest.raises(GainSetError, match="format") as exc:
            gi.decode(bad)
        assert exc.value.reason is Reason.MALFORMED


def test_the_reserved_byte_keeps_the_version_on_its_8_byte_boundary_and_must_be_0():
    at = gi.offsets(3)
    assert at["version"] % 8 == 0 and at["adc_zero"] % 4 == 0 and at["A"] % 4 == 0
    image = gi.encode(paper_gainset())
    assert image[at["reserved"]] == 0
    with pytest.raises(GainSetError, match="reserved byte 0, found 7") as exc:
        gi.decode(_resealed(image, **{f"o{at['reserved']}": 7}))
    assert exc.value.reason is Reason.MALFORMED


def test_a_length_that_is_not_the_size_of_its_n_is_malformed():
    image = gi.encode(paper_gainset())
    n_at = gi.offsets(0)["n"]
    with pytest.raises(GainSetError, match=r"expected 100 bytes for n = 2, found 136"):
        gi.decode(_resealed(image, **{f"o{n_at}": 2}))
    with pytest.raises(GainSetError, match=f"expected {gi.SIZE_MIN}..{gi.SIZE_MAX} bytes, found 4"):
        gi.decode(image[:4])


def test_verdict_is_parse_of_the_same_integers():
    gs = paper_gainset("r02")
    assert gi.verdict(gi.encode(gs), node=1) is Reason.NONE
    assert gi.verdict(gi.encode(gs), node=2) is Reason.NODE
    doc = paper_doc("r02")
    doc["K"]["q"][1] = -(1 << 31)                 # -K[1] does not fit int32: parse says overflow
    with pytest.raises(GainSetError, match=r"-K\[1\]"):
        gainset.parse(gainset.seal(doc))
    raw = dict(vars(gs))
    raw["K"] = tuple(doc["K"]["q"])
    assert gi.verdict(gi.encode(type("G", (), raw)), node=1) is Reason.OVERFLOW


def test_verdict_of_a_unit_holding_fewer_states_is_dimensions_after_node_and_version():
    gs = paper_gainset("r02")                   # n = 3
    assert gi.verdict(gi.encode(gs), node=1, n_max=2) is Reason.DIMENSIONS
    assert gi.verdict(gi.encode(gs), node=9, n_max=2) is Reason.NODE


def test_a_value_that_does_not_fit_its_field_is_refused_naming_it():
    raw = dict(vars(paper_gainset()))
    raw["sA"] = 300
    with pytest.raises(GainSetError, match="'sA' does not fit 'B'"):
        gi.encode(type("G", (), raw))


def test_setpoint_image_round_trips_and_checks_its_crc():
    image = gi.encode_setpoint(-(5 << 16), apply_at=40)
    assert len(image) == gi.SETPOINT_SIZE
    assert gi.decode_setpoint(image)["y0_q16"] == -(5 << 16)
    with pytest.raises(GainSetError, match="CRC-32"):
        gi.decode_setpoint(image[:-1] + bytes((image[-1] ^ 1,)))


def test_generated_c_header_matches_the_layout():
    out = subprocess.run([sys.executable, "firmware/tools/gsimage_h.py", "--check"], cwd=ROOT,
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def test_c_header_check_fails_when_the_header_drifts(tmp_path, monkeypatch):
    sys.path.insert(0, str(ROOT / "firmware" / "tools"))
    import gsimage_h
    drifted = tmp_path / "gsimage.h"
    drifted.write_text(gsimage_h.render().replace("GSIMAGE_HEAD 44u", "GSIMAGE_HEAD 45u"))
    monkeypatch.setattr(gsimage_h, "HEADER", drifted)
    assert gsimage_h.main(["--check"]) == 1
