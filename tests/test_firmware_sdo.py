"""The C gain-set download (firmware/src/sdo.c, host build) against contract.sdo and contract.gainset_image."""
import os
import random
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import pytest

from contract import frames as fr, gainset_image as gi, sdo
from contract.reasons import Reason
from loophelpers import paper_gainset

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "firmware" / "tools"))
import fwcases  # noqa: E402
import fwharness as fw  # noqa: E402
import fwsdo  # noqa: E402


TOOLS = Path(__file__).resolve().parent.parent / "firmware" / "tools"
ASAN_LIB = os.environ.get("FW_SDO_ASAN_LIB")     # set by the ASan run below: these tests on that library


@pytest.fixture(scope="module", params=[4, 8])
def lib(request):
    fw.need(fw.HOST_TOOLS)
    if ASAN_LIB:
        if request.param != 8:
            pytest.skip("the ASan run takes the N_MAX = 8 library it was given")
        return fwsdo.attach(fw.Lib(ASAN_LIB))
    return fwsdo.attach(fw.load(request.param))


def _send(unit, frame) -> list:
    return [sdo.decode(cid, data) for cid, data in unit.sdo(*sdo.encode(frame))]


def _download(unit, image: bytes, index: int = sdo.INDEX) -> tuple[sdo.Download, list]:
    """The Python client against the C server: (the client, every answer that was not a transfer step)."""
    client, extra = sdo.Download(unit.node, image, index), []
    frame = client.first()
    while frame is not None:
        answers = _send(unit, frame)
        frame = None
        for a in answers:
            nxt = client.on_frame(a)
            if isinstance(a, sdo.StagedAck):
                extra.append(a)
            frame = frame or nxt
    return client, extra


def _sample(unit, l: int, adc: int) -> list:
    out = unit.frame(*fr.encode(fr.Sync(l)))
    out += unit.frame(*fr.encode(fr.Adc(node=unit.node, value=adc, sample=l, counter=l)))
    return [sdo.decode(c, d) if sdo.is_sdo(c) else fr.decode(c, d) for c, d in out]


def test_crc32_in_c_is_zlibs(lib):
    rng = random.Random(3)
    for k in [0, 1, 9, *rng.sample(range(2, 600), 30)]:
        data = bytes(rng.randrange(256) for _ in range(k))
        assert lib.sdo_crc32(0, data, len(data)) == zlib.crc32(data)


@pytest.fixture
def acks(lib):
    """Skip unless the app acks what it applies (the state machine; the interim app.c did not)."""
    if not fwsdo.acks_applied(lib):
        pytest.skip("firmware/src/app.c acks nothing yet (the interim app, before the state machine)")


def test_download_is_answered_frame_by_frame_and_a_unit_without_a_set_applies_it_at_once(lib, acks):
    gs = paper_gainset("r02")
    unit = fwsdo.HostUnit(lib, node=1)
    client, extra = _download(unit, gi.encode(gs))
    assert client.done and client.abort is None                 # no sample yet: the last is -1, mod 2^16
    assert extra == [sdo.StagedAck(1, 0, 0xFFFF, gs.version & 0xFFFFFFFF, boundary=True)]
    got = _sample(unit, 0, gs.adc_zero)
    running = unit.app.loop.gs.contents
    q = list(running.q)                         # A, B, C, F, K packed for n (gainset.h)
    for f in gi.LAYOUT:
        if f.member and f.count == "1":
            assert getattr(running, f.name) == getattr(gs, f.name), f.name
        elif f.member:
            k = len(getattr(gs, f.name))
            assert tuple(q[:k]) == getattr(gs, f.name), f.name
            q = q[k:]
    assert any(isinstance(f, fr.Dac) and f.version == gs.version & 0xFFFF for f in got)


def _resealed(data: bytearray) -> bytes:
    return bytes(data[:-4]) + struct.pack("<I", zlib.crc32(bytes(data[:-4])))


EDGE_U8 = (0, 1, 2, 15, 16, 17, 24, 25, 29, 30, 31, 127, 128, 255)
EDGE_I32 = (-(1 << 31), -(1 << 31) + 1, -65536, -1, 0, 1, 4095, 65535, 65536, (1 << 30), (1 << 31) - 1)
EDGE_U64 = (0, 1, 2, (1 << 63) - 1, 1 << 63, (1 << 64) - 1)


def _hostile(rng, image: bytes) -> bytes:
    """``image`` with one to three member fields set to edge values (CRC made right), or broken otherwise."""
    n = image[gi.offsets(0)["n"]]
    at, data = gi.offsets(n), bytearray(image)
    roll = rng.random()
    if roll < 0.07:                                       # the CRC, the format, the flags, the order, reserved
        i = rng.choice([len(data) - 1, 0, 1, at["n"], at["reserved"]])
        data[i] = (data[i] + rng.randrange(1, 256)) & 0xFF
        return bytes(data) if i == len(data) - 1 else _resealed(data)
    fields = [f for f in gi.LAYOUT if f.member and f.name != "n"]
    for f in rng.sample(fields, rng.randint(1, 3)):
        k = gi.COUNTS[f.count](n)
        i = rng.randrange(k)
        v = rng.choice({"B": EDGE_U8, "i": EDGE_I32, "Q": EDGE_U64}[f.code])
        if f.code == "i" and rng.random() < 0.3:
            v = rng.randrange(-(1 << 31), 1 << 31)
        struct.pack_into("<" + f.code, data, at[f.name] + i * f.width, v)
    return _resealed(data)


def _verdict(unit, image: bytes) -> int:
    client, extra = _download(unit, image)
    assert client.done and client.abort is None
    return extra[0].reason if extra else 0


def test_c_verdict_is_pythons_on_random_designs_and_hostile_images(lib):
    rng = random.Random(2024)
    cases = fwcases.random_cases(60, seed=5)
    checked = {}
    for case in cases:
        image = gi.encode(case.gs)
        empty = gi.encode(type("G", (), dict(vars(case.gs), n=0, A=(), B=(), C=(), F=(), K=case.gs.K[:1])))
        for candidate in [image, empty] + [_hostile(rng, image) for _ in range(12)]:
            want = gi.verdict(candidate, node=case.gs.node, n_max=lib.n_max)
            got = _verdict(fwsdo.HostUnit(lib, node=case.gs.node), candidate)
            assert got == want, (case.gs.n, candidate.hex())
            checked[want] = checked.get(want, 0) + 1
    # every refusal kind the image checks give was met, and accepted ones too
    assert {Reason.NONE, Reason.CHECKSUM, Reason.MALFORMED, Reason.NODE, Reason.DIMENSIONS,
            Reason.OVERFLOW} <= set(checked), checked


def test_an_accumulator_that_can_leave_int64_is_refused_by_the_c_bound_as_by_python(lib):
    gs = paper_gainset("r02")
    raw = dict(vars(gs))
    raw["A"] = (-(1 << 31),) * 9                # sum |A_0j| 2^31 = 3 * 2^62: beyond int64
    image = gi.encode(type("G", (), raw))
    assert gi.verdict(image, node=1) is Reason.OVERFLOW
    assert _verdict(fwsdo.HostUnit(lib), image) == Reason.OVERFLOW
    raw["A"] = ((1 << 30) - 1,) + (0,) * 8      # 2^61: fits
    assert _verdict(fwsdo.HostUnit(lib), gi.encode(type("G", (), raw))) == gi.verdict(
        gi.encode(type("G", (), raw)), node=1)


def test_transfer_errors_are_cia_301_aborts(lib):
    unit = fwsdo.HostUnit(lib)
    image = gi.encode(paper_gainset())
    assert _send(unit, sdo.Segment(1, 0, b"1234567")) == [sdo.Abort(1, sdo.ABORT_COMMAND)]   # none under way
    assert _send(unit, sdo.Initiate(1, len(image), index=0x2002)) == [sdo.Abort(1, sdo.ABORT_NO_OBJECT)]
    for size in (gi.SIZE_MAX + 1, gi.SIZE_MIN - 1, 0, 1 << 16, (1 << 32) - 1):     # no image's size
        assert _send(unit, sdo.Initiate(1, size)) == [sdo.Abort(1, sdo.ABORT_LENGTH)]
    for size in (gi.SETPOINT_SIZE - 1, gi.SETPOINT_SIZE + 1, gi.SIZE_MIN):
        assert _send(unit, sdo.Initiate(1, size, index=sdo.SETPOINT_INDEX)) == [
            sdo.Abort(1, sdo.ABORT_LENGTH, index=sdo.SETPOINT_INDEX)]
    assert _send(unit, sdo.Initiate(1, len(image))) == [sdo.InitiateOk(1)]
    assert _send(unit, sdo.Segment(1, 1, image[:7])) == [sdo.Abort(1, sdo.ABORT_TOGGLE)]
    assert _send(unit, sdo.Initiate(1, 10 + gi.SIZE_MIN)) == [sdo.InitiateOk(1)]
    assert _send(unit, sdo.Segment(1, 0, image[:7], last=True)) == [sdo.Abort(1, sdo.ABORT_LENGTH)]
    assert unit.sdo(0x601, bytes(3)) == [sdo.encode(sdo.Abort(1, sdo.ABORT_COMMAND))]
    for k, last in ((4, False), (2, True)):              # past the size before the last, or the last short of it
        assert _send(unit, sdo.Initiate(1, gi.SIZE_MIN)) == [sdo.InitiateOk(1)]
        for i in range(7):                               # 49 of 52 bytes
            assert _send(unit, sdo.Segment(1, i & 1, image[7 * i:7 * i + 7])) == [sdo.SegmentOk(1, i & 1)]
        assert _send(unit, sdo.Segment(1, 1, image[:k], last=last)) == [sdo.Abort(1, sdo.ABORT_LENGTH)]
        assert _send(unit, sdo.Segment(1, 0, image[:1])) == [sdo.Abort(1, sdo.ABORT_COMMAND)]     # none under way


def test_another_nodes_requests_and_the_clients_abort_get_no_answer(lib):
    unit = fwsdo.HostUnit(lib, node=3)
    assert unit.sdo(*sdo.encode(sdo.Initiate(4, 99))) == []
    assert _send(unit, sdo.Initiate(3, 99)) == [sdo.InitiateOk(3)]
    assert _send(unit, sdo.Abort(3, sdo.ABORT_TIMEOUT, to_unit=True)) == []
    assert _send(unit, sdo.Segment(3, 0, bytes(7))) == [sdo.Abort(3, sdo.ABORT_COMMAND)]


def test_staged_set_applies_at_apply_at_taken_mod_65536_nearest_the_next_sample(lib, acks):
    first, second = paper_gainset("r1"), paper_gainset("r02", version=2)
    unit = fwsdo.HostUnit(lib)
    _download(unit, gi.encode(first))
    _sample(unit, 0, first.adc_zero)
    client, extra = _download(unit, gi.encode(second, apply_at=(1 << 16) + 4))
    assert client.done and extra == []
    got = {}
    for l in range(1, 7):
        for f in _sample(unit, l, first.adc_zero):
            if isinstance(f, sdo.StagedAck):
                got[l] = f
    assert got == {4: sdo.StagedAck(1, 0, 4, 2, boundary=True)}


def test_a_second_set_while_one_is_staged_is_refused_for_want_of_a_buffer(lib, acks):
    unit = fwsdo.HostUnit(lib)                                   # both sets downloaded: both buffers taken
    _download(unit, gi.encode(paper_gainset("r1")))
    _sample(unit, 0, 2048)
    _download(unit, gi.encode(paper_gainset("r02", version=2), apply_at=50))
    assert _send(unit, sdo.Initiate(1, gi.size(3))) == [sdo.Abort(1, sdo.ABORT_STATE)]


def test_setpoint_image_is_staged_and_acked_at_its_boundary(lib, acks):
    gs = paper_gainset("r02")
    unit = fwsdo.HostUnit(lib, gs=gs)
    _sample(unit, 0, gs.adc_zero)
    y0_q16 = 3 << 16
    client, extra = _download(unit, gi.encode_setpoint(y0_q16, apply_at=2), index=sdo.SETPOINT_INDEX)
    assert client.done and extra == []
    got = {l: [f for f in _sample(unit, l, gs.adc_zero) if isinstance(f, sdo.StagedAck)] for l in (1, 2, 3)}
    assert got == {1: [], 2: [sdo.StagedAck(1, 0, 2, y0_q16, boundary=True, setpoint=True)], 3: []}
    bad = bytearray(gi.encode_setpoint(y0_q16))
    bad[5] ^= 1
    assert _download(unit, bytes(bad), index=sdo.SETPOINT_INDEX)[1] == [
        sdo.StagedAck(1, Reason.CHECKSUM, 0, y0_q16 ^ 0x100, boundary=False, setpoint=True)]


def test_a_setpoint_before_any_set_is_the_start_value_taken_at_once(lib):
    unit = fwsdo.HostUnit(lib)                                   # pre-operational: no set runs
    y0_q16 = -(7 << 16) + 3
    client, extra = _download(unit, gi.encode_setpoint(y0_q16, apply_at=9), index=sdo.SETPOINT_INDEX)
    assert client.done and extra == [sdo.StagedAck(1, 0, 0xFFFF, y0_q16 & 0xFFFFFFFF, boundary=True, setpoint=True)]
    assert unit.app.y0_q16 == y0_q16 and unit.app.n_stage == 0


def _extreme_set(rng, n: int, edge: bool):
    """A set within every range of parse, its coefficients drawn near the int64 bounds of contract.bounds."""
    big = (1 << 31) - 1

    def coeff():
        if edge:
            return rng.choice([-(1 << 31), big, (1 << 30), -(1 << 30) - 1, 0, 1])
        return rng.choice([-1, 1]) * rng.randrange(1 << rng.randrange(1, 32))

    adc_bits, dac_bits = rng.randint(2, 16), rng.randint(2, 16)
    sX, sU = rng.randint(0, min(24, 29 - adc_bits)), rng.randint(0, min(24, 29 - dac_bits))
    sK = rng.randint(max(0, sU - sX), 30)
    dac_max = (1 << dac_bits) - 1
    u_min = rng.randint(0, dac_max)
    u_max = rng.randint(u_min, dac_max)
    return type("G", (), dict(
        node=1, version=rng.randint(1, (1 << 63) - 1), n=n, sA=rng.randint(0, 30), sB=rng.randint(0, 30),
        sC=rng.choice([0, rng.randint(0, 30)]), sF=rng.randint(0, 30), sK=sK, sX=sX, sU=sU, adc_bits=adc_bits,
        dac_bits=dac_bits, adc_zero=rng.randint(0, (1 << adc_bits) - 1), dac_zero=rng.randint(0, dac_max),
        u_min=u_min, u_max=u_max, u_safe=rng.randint(u_min, u_max), A=tuple(coeff() for _ in range(n * n)),
        B=tuple(coeff() for _ in range(n)), C=tuple(coeff() for _ in range(n)), F=tuple(coeff() for _ in range(n)),
        K=tuple(coeff() for _ in range(n + 1))))


def test_c_int64_bound_is_pythons_on_sets_drawn_at_the_edges(lib):
    rng = random.Random(77)
    seen = set()
    for k in range(3000):
        gs = _extreme_set(rng, rng.randint(1, lib.n_max), edge=k % 2 == 0)
        want = gi.verdict(gi.encode(gs), node=1, n_max=lib.n_max)
        assert lib.sdo_check(lib.gainset(gs), 1) == want, vars(gs)
        seen.add(want)
    assert seen == {Reason.NONE, Reason.OVERFLOW}


def test_c_int64_bound_at_the_exact_edges_of_the_innovation_term():
    # C sums to 2^32 - 1: c = (2^32 - 1) 2^31 fits; with sC = 0 the term W + c = 2^63 does not, with sC = 1
    # its rounding term c + 1 does
    fw.need(fw.HOST_TOOLS)
    lib = fwsdo.attach(fw.load(4))
    base = dict(vars(paper_gainset("r02")))
    for sC, want in ((0, Reason.OVERFLOW), (1, Reason.NONE)):
        gs = type("G", (), dict(base, C=((1 << 31) - 1, -(1 << 31), 0), sC=sC))
        assert gi.verdict(gi.encode(gs), node=1) is want
        assert lib.sdo_check(lib.gainset(gs), 1) == want


ASAN_TESTS = ("verdict or leave_int64 or drawn_at_the_edges or aborts or another_node or apply_at or second_set or setpoint"
              " or every_chain or every_limit")


@pytest.mark.slow
def test_the_download_under_asan_and_ubsan_is_silent_on_random_and_hostile_images():
    """This file's download tests again, in a Python that loads the ASan/UBSan library (N_MAX = 8)."""
    if ASAN_LIB:
        pytest.skip("already the run under ASan")
    fw.need(fw.HOST_TOOLS)
    fw.make("host-asan", n_max=8)
    env = dict(fw.asan_env(TOOLS), FW_SDO_ASAN_LIB=str(fw.build_dir(8) / "asan" / "libunit.so"))
    res = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", __file__, "-k", ASAN_TESTS],
                         capture_output=True, text=True, timeout=900, env=env, cwd=Path(fw.FIRMWARE).parent)
    out = res.stdout + res.stderr
    assert res.returncode == 0 and "Sanitizer" not in out and "runtime error" not in out, out[-3000:]
    assert " passed" in res.stdout and "failed" not in res.stdout, res.stdout[-1000:]


# -- every chain of the int64 bound and every range of parse, one count inside and one just outside ----------

W, INT64_MAX = 1 << 31, (1 << 63) - 1


def _quiet_set(rng, n: int, **over):
    """A set within every range of parse whose coefficients are all 0 (every chain fits), ``over`` applied."""
    adc_bits, dac_bits = rng.randint(2, 16), rng.randint(2, 16)
    sX, sU = rng.randint(0, min(24, 29 - adc_bits)), rng.randint(0, min(24, 29 - dac_bits))
    dac_max = (1 << dac_bits) - 1
    u_min = rng.randint(0, dac_max)
    u_max = rng.randint(u_min, dac_max)
    raw = dict(node=1, version=1, n=n, sA=rng.randint(0, 30), sB=rng.randint(0, 30), sC=rng.randint(0, 30),
               sF=rng.randint(0, 30), sK=rng.randint(max(0, sU - sX), 30), sX=sX, sU=sU, adc_bits=adc_bits,
               dac_bits=dac_bits, adc_zero=rng.randint(0, (1 << adc_bits) - 1), dac_zero=rng.randint(0, dac_max),
               u_min=u_min, u_max=u_max, u_safe=rng.randint(u_min, u_max), A=(0,) * (n * n), B=(0,) * n,
               C=(0,) * n, F=(0,) * n, K=(0,) * (n + 1))
    raw.update(over)
    return raw


def _magnitudes(rng, total: int, k: int) -> tuple:
    """k int32 whose magnitudes sum to ``total`` (<= k 2^31), signs drawn (a magnitude 2^31 is -2^31)."""
    out = []
    for j in range(k):
        m = min(total, W, max(0, total - (k - j - 1) * (W - 1)) + rng.randrange(W))
        m = min(m, total)
        total -= m
        out.append(-m if m == W or rng.random() < 0.5 else m)
    assert total == 0
    rng.shuffle(out)
    return tuple(out)


def _u(raw) -> int:
    return max(raw["dac_zero"], (1 << raw["dac_bits"]) - 1 - raw["dac_zero"])


def _edge_pairs(rng, n: int):
    """(chain, set one count inside, set one count outside) for each chain of sdo.c's bounds_fit."""
    for _ in range(40):                                    # predict row i: S W + b + 2^(sA-1), S = sum |A_i.|
        raw, i = _quiet_set(rng, n), rng.randrange(n)
        B = list(raw["B"])
        B[i] = rng.choice([1, -1]) * rng.randrange(1 << rng.randrange(0, 32)) or 1
        raw["B"] = tuple(B)
        s, bu = raw["sB"] - raw["sA"] - raw["sX"], abs(B[i]) * _u(raw)
        b = (bu >> s) + 1 if s > 0 else bu << -s
        t = b + ((1 << raw["sA"]) >> 1)
        if t > INT64_MAX:
            continue
        S = (INT64_MAX - t) // W
        for total, side in ((S, 0), (S + 1, 1)):
            if total <= n * W:
                A = list(raw["A"])
                A[i * n:(i + 1) * n] = _magnitudes(rng, total, n)
                yield "predict", side, dict(raw, A=tuple(A))
    for _ in range(40):                                    # B_i u >> s (s > 0) with its +1 carrying t to a multiple of W
        s = rng.randint(1, 15)                             # U = 2^s (dac_zero 2^s - 1 of s + 1 bits): b = |B_i| + 1
        raw = _quiet_set(rng, n, sX=0, dac_bits=s + 1, dac_zero=(1 << s) - 1, u_min=0, u_max=0, u_safe=0, sU=0)
        raw["sA"] = rng.randint(0, 30 - s)
        raw["sB"], i = raw["sA"] + s, rng.randrange(n)
        B = list(raw["B"])
        B[i] = rng.choice([1, -1]) * (W - 1 - ((1 << raw["sA"]) >> 1))      # t = b + 2^(sA-1) = W exactly
        for total, side in (((1 << 32) - 2, 0), ((1 << 32) - 1, 1)):
            if total <= n * W:
                A = list(raw["A"])
                A[i * n:(i + 1) * n] = _magnitudes(rng, total, n)
                yield "round", side, dict(raw, A=tuple(A), B=tuple(B))
    for _ in range(40):                                    # the left shift of B_i U alone, and with 2^(sA-1)
        raw, i = _quiet_set(rng, n, sB=0), rng.randrange(n)
        k, U = raw["sA"] + raw["sX"], _u(raw)
        top = INT64_MAX - ((1 << raw["sA"]) >> 1) if rng.random() < 0.5 else INT64_MAX
        m = top // (U << k)                               # the largest |B_i| whose term fits
        for v, side in ((m, 0), (m + 1, 1)):
            if 0 < v < W:
                B = list(raw["B"])
                B[i] = rng.choice([v, -v])
                yield "shift", side, dict(raw, B=tuple(B))
    for _ in range(10):                                    # the innovation: sum |C| + (sC == 0) <= 2^32 - 1
        raw = _quiet_set(rng, n, sC=rng.choice([0, 0, 1, rng.randint(1, 30)]))
        S = (1 << 32) - 1 - (raw["sC"] == 0)
        for total, side in ((S, 0), (S + 1, 1)):
            if total <= n * W:
                yield "innovation", side, dict(raw, C=_magnitudes(rng, total, n))
    for _ in range(20):                                    # du: sum |K| + floor(2^(d-1) / W) <= 2^32 - 1
        raw = _quiet_set(rng, n)
        d = raw["sK"] + raw["sX"] - raw["sU"]
        S = (1 << 32) - 1 - ((1 << d >> 1) >> 31 if d > 0 else 0)
        for total, side in ((S, 0), (S + 1, 1)):
            if total <= W + n * (W - 1):
                K = _magnitudes(rng, total - min(total, W), n) if total > W else (0,) * n
                k0 = min(total, W)
                K = (-k0 if k0 == W or rng.random() < 0.5 else k0,) + K
                if all(k != -W for k in K[1:]):
                    yield "du", side, dict(raw, K=K)
    for _ in range(4):                                     # -K[i], i >= 1 (K[0] = -2^31 is fine)
        raw, i = _quiet_set(rng, n), rng.randrange(1, n + 1)
        for v, side in ((-W + 1, 0), (-W, 1)):
            K = list(raw["K"])
            K[i] = v
            yield "-K", side, dict(raw, K=tuple(K), sK=30, sX=0, sU=0)
        yield "-K", 0, dict(raw, K=(-W,) + raw["K"][1:])


def test_c_int64_bound_is_pythons_one_count_each_side_of_every_chain(lib):
    rng = random.Random(301)
    straddled = {}
    for n in sorted({1, 2, lib.n_max}):
        for chain, side, raw in _edge_pairs(rng, n):
            gs = type("G", (), raw)
            want = gi.verdict(gi.encode(gs), node=1, n_max=lib.n_max)
            assert lib.sdo_check(lib.gainset(gs), 1) == want, (chain, side, raw)
            if want == (Reason.NONE, Reason.OVERFLOW)[side]:
                straddled[chain, side] = straddled.get((chain, side), 0) + 1
    # each chain was met one count inside (fits) and one just outside (refused)
    assert {(c, s) for c in ("predict", "round", "shift", "innovation", "du", "-K") for s in (0, 1)} <= set(straddled), \
        straddled


def test_c_range_checks_are_pythons_at_every_limit(lib):
    rng = random.Random(302)
    checked = set()
    for _ in range(12):
        n = rng.randint(1, lib.n_max)
        raw = _quiet_set(rng, n)
        lim = {"node": (1, 127), "version": (1, INT64_MAX), "sA": (0, 30), "sB": (0, 30), "sC": (0, 30),
               "sF": (0, 30), "sK": (max(0, raw["sU"] - raw["sX"]), 30), "sX": (0, min(24, 29 - raw["adc_bits"])),
               "sU": (0, min(24, 29 - raw["dac_bits"], raw["sK"] + raw["sX"])),
               "adc_bits": (2, min(16, 29 - raw["sX"])), "dac_bits": (2, min(16, 29 - raw["sU"])),
               "adc_zero": (0, (1 << raw["adc_bits"]) - 1), "dac_zero": (0, (1 << raw["dac_bits"]) - 1),
               "u_min": (0, raw["u_max"]), "u_max": (raw["u_safe"], (1 << raw["dac_bits"]) - 1),
               "u_safe": (raw["u_min"], raw["u_max"])}
        for name, (lo, hi) in lim.items():
            for v in (lo - 1, lo, hi, hi + 1):
                width = {"version": 64, "adc_zero": 32, "dac_zero": 32, "u_min": 32, "u_max": 32, "u_safe": 32}
                bits = width.get(name, 8)
                if bits == 32:
                    v = (v + (1 << 31)) % (1 << 32) - (1 << 31)
                else:
                    v %= 1 << bits
                image = gi.encode(type("G", (), dict(raw, **{name: v})))
                want = gi.verdict(image, node=1, n_max=lib.n_max)
                assert _verdict(fwsdo.HostUnit(lib), image) == want, (name, v, raw)
                checked.add(want)
        for m in sorted({0, 1, n, lib.n_max, min(lib.n_max + 1, gi.N_MAX)}):        # n: DIMENSIONS outside 1..N_MAX
            image = gi.encode(type("G", (), _quiet_set(rng, m, **{k: raw[k] for k in lim if k != "sA"})))
            want = gi.verdict(image, node=1, n_max=lib.n_max)
            assert _verdict(fwsdo.HostUnit(lib), image) == want, (m, raw)
            checked.add(want)
    assert {Reason.NONE, Reason.OVERFLOW, Reason.NODE, Reason.DIMENSIONS} <= checked, checked
