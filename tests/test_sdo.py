"""contract.sdo: the SDO frames of the gain-set download, byte for byte, and the client's state machine."""
import pytest

from contract import sdo
from contract.errors import FrameError


def test_initiate_is_ccs1_with_size_on_0x600_plus_node():
    # CiA 301: 0x21 = ccs 1 (initiate download), e = 0 (segmented), s = 1 (size indicated)
    assert sdo.encode(sdo.Initiate(5, 135)) == (0x605, bytes.fromhex("21002001" "87000000"))


def test_segment_command_carries_toggle_unused_count_and_last():
    # 3 data bytes: n = 4 unused -> bits 3..1 = 100; toggle 1 -> bit 4; last -> bit 0: 0b0001_1001
    assert sdo.encode(sdo.Segment(1, 1, b"\x01\x02\x03", last=True)) == (0x601, bytes.fromhex("19010203" "00000000"))
    assert sdo.encode(sdo.Segment(1, 0, bytes(range(7)))) == (0x601, bytes.fromhex("00000102030405" "06"))


def test_every_frame_decodes_to_itself():
    frames = [sdo.Initiate(3, 99), sdo.Initiate(3, 16, sdo.SETPOINT_INDEX), sdo.Segment(3, 1, b"ab", True),
              sdo.Segment(3, 0, b""), sdo.Abort(3, sdo.ABORT_TOGGLE), sdo.Abort(3, sdo.ABORT_TIMEOUT, to_unit=True),
              sdo.InitiateOk(3), sdo.SegmentOk(3, 1), sdo.StagedAck(3, 8, 30, 0xDEADBEEF, boundary=False),
              sdo.StagedAck(3, 0, 65535, 7, boundary=True, setpoint=True)]
    for f in frames:
        assert sdo.decode(*sdo.encode(f)) == f


def test_responses_are_on_0x580_plus_node():
    assert sdo.encode(sdo.InitiateOk(7)) == (0x587, bytes.fromhex("60002001" "00000000"))
    assert sdo.encode(sdo.SegmentOk(7, 1)) == (0x587, bytes.fromhex("30" + "00" * 7))
    assert sdo.encode(sdo.Abort(7, 0x05030000)) == (0x587, bytes.fromhex("80002001" "00000305"))


def test_decode_refuses_other_ids_lengths_commands_and_reserved_bytes():
    with pytest.raises(FrameError, match="not an SDO") as exc:
        sdo.decode(0x281, bytes(8))
    assert exc.value.kind == "id"
    with pytest.raises(FrameError, match="expected 8 data bytes, found 7") as exc:
        sdo.decode(0x601, bytes(7))
    assert exc.value.kind == "length"
    for cid, data in ((0x601, "40" + "00" * 7), (0x581, "61" + "00" * 7), (0x601, "1d0102" + "00000000ff"),
                      (0x581, "20" + "00" * 6 + "01")):
        with pytest.raises(FrameError, match="reserved bytes") as exc:
            sdo.decode(cid, bytes.fromhex(data))
        assert exc.value.kind == "field"


def test_segments_split_an_image_into_sevens_with_alternating_toggles():
    segs = sdo.segments(1, bytes(range(16)))
    assert [s.data for s in segs] == [bytes(range(7)), bytes(range(7, 14)), bytes((14, 15))]
    assert [s.toggle for s in segs] == [0, 1, 0] and [s.last for s in segs] == [False, False, True]


def test_download_walks_initiate_segments_and_ends_done():
    d = sdo.Download(2, bytes(range(15)))
    assert d.first() == sdo.Initiate(2, 15)
    sent = [d.on_frame(sdo.InitiateOk(2))]
    while not d.done:
        sent.append(d.on_frame(sdo.SegmentOk(2, sent[-1].toggle)))
    assert sent[-1] is None and b"".join(s.data for s in sent[:-1]) == bytes(range(15))


def test_download_answers_a_wrong_toggle_with_an_abort_and_keeps_the_units_abort_code():
    d = sdo.Download(2, bytes(20))
    d.on_frame(sdo.InitiateOk(2))
    assert d.on_frame(sdo.SegmentOk(2, 1)) == sdo.Abort(2, sdo.ABORT_TOGGLE, to_unit=True)
    d = sdo.Download(2, bytes(20))
    assert d.on_frame(sdo.Abort(2, sdo.ABORT_STATE)) is None and d.abort == sdo.ABORT_STATE and not d.done


def test_download_ignores_other_nodes_and_acks():
    d = sdo.Download(2, bytes(20))
    assert d.on_frame(sdo.InitiateOk(3)) is None
    assert d.on_frame(sdo.StagedAck(2, 0, 1, 1)) is None
    assert d.on_frame(sdo.InitiateOk(2)) == sdo.Segment(2, 0, bytes(7))
