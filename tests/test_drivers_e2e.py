"""CRC-8 SAE J1850 and the E2E checker (drivers/e2e.py)."""
from __future__ import annotations

import pytest

from drivers import DriverConfigError, LayoutError
from drivers.e2e import (
    COUNTER_INVALID,
    COUNTER_JUMP,
    CRC_ERROR,
    NEVER,
    OK,
    OK_SOME_LOST,
    OK_SYNC,
    REPEATED,
    WRONG_LENGTH,
    E2EChecker,
    E2EConfig,
    E2ESpec,
    E2EStatus,
    compile_crc,
    crc8_j1850,
    is_accepted,
)
from runtime.frames import load_frames

MS = 1_000_000


def crc8_bitwise(data: bytes, init: int = 0xFF) -> int:
    """Reference: bit by bit, straight from the definition (poly 0x1D, xorout 0xFF)."""
    crc = init
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


# --- CRC ---------------------------------------------------------------------------------


def test_crc8_check_value():
    # The catalogued check value of CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF).
    assert crc8_j1850(b"123456789") == 0x4B


@pytest.mark.parametrize("hexdata, expected", [
    # AUTOSAR SWS CRC Library, Crc_CalculateCRC8 (SAE J1850) test vectors.
    ("00000000", 0x59),
    ("F20183", 0x37),
    ("0FAA0055", 0x79),
    ("00FF5511", 0xB8),
    ("332255AABBCCDDEEFF", 0xCB),
    ("926B55", 0x8C),
    ("FFFFFFFF", 0x74),
])
def test_crc8_autosar_vectors(hexdata, expected):
    assert crc8_j1850(bytes.fromhex(hexdata)) == expected


def test_crc8_table_matches_bitwise_definition():
    import random

    rng = random.Random(1)
    for n in range(0, 12):
        for _ in range(20):
            data = bytes(rng.randrange(256) for _ in range(n))
            init = rng.randrange(256)
            assert crc8_j1850(data, init) == crc8_bitwise(data, init)


@pytest.mark.parametrize("crc_index", [0, 3, 7])
def test_compiled_crc_covers_data_id_then_payload_without_crc_byte(crc_index):
    payload = bytearray(range(0x10, 0x18))
    payload[crc_index] = 0xAA  # whatever sits in the CRC byte must not matter
    fn = compile_crc(0x1234, 8, crc_index)
    body = bytes(b for i, b in enumerate(payload) if i != crc_index)
    assert fn(bytes(payload)) == crc8_bitwise(bytes([0x34, 0x12]) + body)
    payload[crc_index] = 0x55
    assert fn(bytes(payload)) == crc8_bitwise(bytes([0x34, 0x12]) + body)


def test_compile_crc_rejects_bad_arguments():
    with pytest.raises(LayoutError):
        compile_crc(0x10000, 8, 0)
    with pytest.raises(LayoutError):
        compile_crc(1, 4, 4)


# --- checker -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def codec():
    return load_frames()["position"]


def frame(codec, counter, pos=0.1, vel=0.0):
    return codec.encode((pos, vel), counter)


def test_status_values_and_acceptance():
    assert [int(s) for s in E2EStatus] == list(range(8))
    assert (OK, OK_SOME_LOST, OK_SYNC) == (E2EStatus.OK, E2EStatus.OK_SOME_LOST, E2EStatus.OK_SYNC)
    assert all(is_accepted(s) for s in (OK, OK_SOME_LOST, OK_SYNC))
    assert not any(is_accepted(s) for s in (WRONG_LENGTH, CRC_ERROR, COUNTER_INVALID, REPEATED, COUNTER_JUMP))


def test_good_sequence_with_wrap_is_accepted(codec):
    chk = E2EChecker.for_codec(codec)
    statuses = [chk.check(frame(codec, i), i * MS) for i in range(40)]  # wraps 14 -> 0 twice
    assert statuses[0] == OK_SYNC
    assert statuses[1:] == [OK] * 39
    assert chk.accepted == 40 and chk.lost == 0 and chk.counter_errors == 0
    assert chk.last_counter == 39 % 15
    assert chk.t_last_ns == 39 * MS


def test_counter_15_is_never_sent_and_rejected(codec):
    assert {codec.decode_counter(frame(codec, i)) for i in range(100)} == set(range(15))
    chk = E2EChecker(codec.e2e)
    good = frame(codec, 3)
    forged = bytearray(good)
    forged[1] |= 0x0F  # counter 15 ...
    forged[0] = compile_crc(codec.data_id, 8, 0)(bytes(forged))  # ... with a valid CRC
    assert chk.check(bytes(forged), 0) == COUNTER_INVALID
    assert chk.check(good, 1) == OK_SYNC


def assert_state_unchanged(chk, counter, t):
    assert chk.last_counter == counter
    assert chk.t_last_ns == t


def test_rejections_do_not_move_state(codec):
    chk = E2EChecker.for_codec(codec)
    assert chk.check(frame(codec, 4), 1 * MS) == OK_SYNC
    assert chk.check(frame(codec, 5), 2 * MS) == OK

    bad_crc = bytearray(frame(codec, 6))
    bad_crc[0] ^= 0x01
    assert chk.check(bytes(bad_crc), 3 * MS) == CRC_ERROR
    assert_state_unchanged(chk, 5, 2 * MS)

    flipped = bytearray(frame(codec, 6))
    flipped[5] ^= 0x40  # a payload bit: CRC catches it
    assert chk.check(bytes(flipped), 3 * MS) == CRC_ERROR

    assert chk.check(frame(codec, 5, pos=0.2), 4 * MS) == REPEATED  # replay of the last counter
    assert_state_unchanged(chk, 5, 2 * MS)

    assert chk.check(frame(codec, 6)[:7], 5 * MS) == WRONG_LENGTH
    assert chk.check(frame(codec, 6) + b"\0", 5 * MS) == WRONG_LENGTH
    assert_state_unchanged(chk, 5, 2 * MS)

    assert chk.check(frame(codec, 5 + 1 + chk.max_delta), 6 * MS) == COUNTER_JUMP
    assert_state_unchanged(chk, 5, 2 * MS)
    assert chk.consecutive_errors == 6

    # The next genuine frame, with the expected counter, is still accepted.
    assert chk.check(frame(codec, 6), 7 * MS) == OK
    assert_state_unchanged(chk, 6, 7 * MS)
    assert chk.consecutive_errors == 0
    assert chk.crc_errors == 2 and chk.length_errors == 2 and chk.counter_errors == 2
    assert chk.accepted == 3 and chk.lost == 0


def test_wrong_data_id_fails_crc(codec):
    other = E2ESpec(**{**codec.e2e.__dict__, "data_id": codec.data_id ^ 0x0100})
    chk = E2EChecker(other)
    assert chk.check(frame(codec, 0), 0) == CRC_ERROR


def test_lost_frames_are_counted(codec):
    chk = E2EChecker(codec.e2e, max_delta=3)
    chk.check(frame(codec, 13), 0)
    assert chk.check(frame(codec, 1), MS) == OK_SOME_LOST   # 14, 0 lost (wrap)
    assert chk.lost == 2
    assert chk.check(frame(codec, 3), 2 * MS) == OK_SOME_LOST  # 2 lost
    assert chk.lost == 3
    assert chk.check(frame(codec, 7), 3 * MS) == COUNTER_JUMP  # delta 4 > 3
    assert chk.lost == 3 and chk.last_counter == 3


def test_going_backwards_is_a_jump(codec):
    chk = E2EChecker(codec.e2e, max_delta=3)
    chk.check(frame(codec, 8), 0)
    assert chk.check(frame(codec, 6), 1) == COUNTER_JUMP
    assert chk.last_counter == 8


def test_resync_after_consecutive_in_order_frames(codec):
    chk = E2EChecker(codec.e2e, max_delta=2, resync_frames=3)
    chk.check(frame(codec, 0), 0)
    # Sender restarted at counter 9: two in-order frames are not enough ...
    assert chk.check(frame(codec, 9), 1 * MS) == COUNTER_JUMP
    assert chk.check(frame(codec, 10), 2 * MS) == COUNTER_JUMP
    assert_state_unchanged(chk, 0, 0)
    # ... the third locks on.
    assert chk.check(frame(codec, 11), 3 * MS) == OK_SYNC
    assert_state_unchanged(chk, 11, 3 * MS)
    assert chk.resyncs == 1
    assert chk.check(frame(codec, 12), 4 * MS) == OK


def test_resync_needs_an_unbroken_run(codec):
    chk = E2EChecker(codec.e2e, max_delta=2, resync_frames=3)
    chk.check(frame(codec, 0), 0)
    for c in (9, 10, 5, 6):  # the run 9, 10 is broken by 5
        assert chk.check(frame(codec, c), MS) == COUNTER_JUMP
    assert chk.last_counter == 0 and chk.resyncs == 0


def test_resync_disabled_and_reset(codec):
    chk = E2EChecker(codec.e2e, max_delta=2, resync_frames=0)
    chk.check(frame(codec, 0), 0)
    for c in range(5, 12):
        assert chk.check(frame(codec, c), MS) == COUNTER_JUMP
    chk.reset()
    assert chk.age_ns(10 * MS) == NEVER and not chk.is_fresh(10 * MS, MS)
    assert chk.check(frame(codec, 12), 10 * MS) == OK_SYNC
    assert chk.accepted == 2  # statistics survive reset()


def test_freshness_uses_last_accepted_receipt_time(codec):
    chk = E2EChecker.for_codec(codec, E2EConfig(stale_periods=5))
    assert chk.timeout_ns == 5 * MS
    assert chk.age_ns(0) == NEVER
    assert not chk.is_fresh(0)
    chk.check(frame(codec, 0), 100 * MS)
    assert chk.age_ns(103 * MS) == 3 * MS
    assert chk.is_fresh(105 * MS)          # age == timeout is still fresh
    assert not chk.is_fresh(105 * MS + 1)
    assert chk.is_fresh(106 * MS, timeout_ns=10 * MS)
    # A rejected frame does not refresh.
    assert chk.check(frame(codec, 0), 104 * MS) == REPEATED
    assert not chk.is_fresh(110 * MS)
    assert chk.check(frame(codec, 1), 110 * MS) == OK
    assert chk.is_fresh(110 * MS)


def test_healthy_combines_freshness_and_error_streak(codec):
    chk = E2EChecker.for_codec(codec, E2EConfig(max_consecutive_errors=2, stale_periods=10))
    chk.check(frame(codec, 0), 0)
    assert chk.healthy(MS)
    chk.check(frame(codec, 0), MS)
    assert chk.healthy(MS)
    chk.check(frame(codec, 0), MS)
    assert not chk.healthy(MS)  # two bad in a row
    chk.check(frame(codec, 1), 2 * MS)
    assert chk.healthy(2 * MS)
    assert not chk.healthy(13 * MS)  # stale


def test_checker_argument_checks(codec):
    with pytest.raises(DriverConfigError):
        E2EChecker(codec.e2e, max_delta=15)
    with pytest.raises(DriverConfigError):
        E2EChecker(codec.e2e, max_delta=0)
    sync = load_frames()["sync"]  # every frame of the default layout has E2E now: strip it
    plain = type("Plain", (), {"e2e": None, "name": sync.name, "period_s": sync.period_s})()
    with pytest.raises(LayoutError):
        E2EChecker.for_codec(plain)


def test_e2e_config_defaults_respect_their_ranges():
    from runtime.config.schema import build, validate_defaults

    validate_defaults(E2EConfig)
    assert build(E2EConfig, {"max_delta": 2}, "e2e").max_delta == 2
    with pytest.raises(ValueError, match="e2e.max_delta"):
        build(E2EConfig, {"max_delta": 9}, "e2e")


