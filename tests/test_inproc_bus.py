"""drivers/inproc.py (interface ``arcnn_inproc``) against python-can's ``virtual``.

``TestBackToBack`` runs the same python-can-level contract on both interfaces;
the tests below it cover what only ``arcnn_inproc`` promises (no deepcopy, no
exception or clock on a poll, delivery-time filters, sends that never block
for ever).  Node-level tests over both interfaces are in test_drivers_bus.py.
"""
from __future__ import annotations

import sys
import threading
import time
import uuid

import can
import pytest
from can.interfaces import virtual

from drivers import inproc
from drivers.inproc import INPROC_INTERFACE, InProcessBus

INTERFACES = ["virtual", INPROC_INTERFACE]
SANITY_S = 10.0  # a wait that took longer than this is a hang, not a slow VM
# A blocked thread waits this long unless woken; a join of SANITY_S then tells "woken" from
# "timed out" (a lost wake-up still ends with the frame, only 2 x SANITY_S late).
LONG_S = 2 * SANITY_S


def unique_channel() -> str:
    return f"inproc-test-{uuid.uuid4().hex[:12]}"


def registry(interface: str) -> dict:
    return virtual.channels if interface == "virtual" else inproc.channels


def members(interface: str, channel: str) -> int:
    """How many buses the interface's registry has on ``channel`` (0 if the channel is gone)."""
    entry = registry(interface).get(channel)
    if entry is None:
        return 0
    return len(entry) if interface == "virtual" else len(entry.members)


@pytest.fixture()
def open_bus():
    """``open_bus(interface, channel, **kw)``: a python-can bus shut down after the test."""
    buses = []

    def _open(interface, channel, **kw):
        bus = can.Bus(interface=interface, channel=channel, ignore_config=True, **kw)
        buses.append(bus)
        return bus

    yield _open
    for bus in buses:
        bus.shutdown()


def msg(can_id=0x181, data=b"\x01\x02\x03", **kw) -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=kw.pop("is_extended_id", False), **kw)


def drain(bus, timeout=0.2) -> list[can.Message]:
    """Every frame that arrives until ``timeout`` passes without one."""
    out = []
    while (m := bus.recv(timeout)) is not None:
        out.append(m)
    return out


# --- registration --------------------------------------------------------------------


def test_registered_as_a_python_can_interface():
    assert INPROC_INTERFACE in can.interfaces.VALID_INTERFACES, (
        "the can.interface entry point is missing: reinstall the package (pip install -e '.[test]')")
    assert can.interfaces.BACKENDS[INPROC_INTERFACE] == ("drivers.inproc", "InProcessBus")
    bus = can.Bus(interface=INPROC_INTERFACE, channel=unique_channel(), ignore_config=True)
    try:
        assert type(bus) is InProcessBus and isinstance(bus, can.BusABC)
    finally:
        bus.shutdown()


def test_bus_config_accepts_both_in_process_interfaces():
    from drivers.bus import INTERFACES, BusConfig
    from runtime.config.schema import build

    assert {"virtual", INPROC_INTERFACE} <= set(INTERFACES)
    for name in ("virtual", INPROC_INTERFACE):
        assert build(BusConfig, {"interface": name}, "bus").interface == name


# --- the shared contract, on both interfaces -------------------------------------------


@pytest.mark.parametrize("interface", INTERFACES)
class TestBackToBack:
    def test_every_other_bus_receives_each_frame(self, interface, open_bus):
        ch = unique_channel()
        tx, a, b = (open_bus(interface, ch) for _ in range(3))
        for i in range(3):
            tx.send(msg(0x100 + i, bytes([i, 0xAA])))
        for rx in (a, b):
            got = [rx.recv(1.0) for _ in range(3)]
            assert [(m.arbitration_id, bytes(m.data), m.is_rx) for m in got] == \
                [(0x100 + i, bytes([i, 0xAA]), True) for i in range(3)]
            assert all(m.channel == ch for m in got)
        assert tx.recv(0) is None  # no echo by default
        assert a.recv(0) is None and b.recv(0) is None

    def test_receive_own_messages(self, interface, open_bus):
        ch = unique_channel()
        tx = open_bus(interface, ch, receive_own_messages=True)
        rx = open_bus(interface, ch)
        tx.send(msg(0x181, b"\x07"))
        echo, other = tx.recv(1.0), rx.recv(1.0)
        assert (echo.arbitration_id, bytes(echo.data), echo.is_rx) == (0x181, b"\x07", False)
        assert (other.arbitration_id, bytes(other.data), other.is_rx) == (0x181, b"\x07", True)
        assert tx.recv(0) is None

    def test_each_receiver_gets_its_own_message_and_data(self, interface, open_bus):
        ch = unique_channel()
        tx, a, b = (open_bus(interface, ch) for _ in range(3))
        sent = msg(0x181, bytearray(b"\x01\x02\x03\x04"))
        tx.send(sent)
        ma, mb = a.recv(1.0), b.recv(1.0)
        assert ma is not mb and ma is not sent and mb is not sent
        assert ma.data is not mb.data and ma.data is not sent.data
        assert isinstance(ma.data, bytearray)
        ma.data[0] = 0xFF
        sent.data[1] = 0xEE
        assert bytes(mb.data) == b"\x01\x02\x03\x04"
        assert bytes(ma.data) == b"\xff\x02\x03\x04"

    def test_all_fields_survive(self, interface, open_bus):
        ch = unique_channel()
        tx, rx = open_bus(interface, ch), open_bus(interface, ch)
        frames = [
            msg(0x1ABCDEF0, b"\x09", is_extended_id=True),
            can.Message(arbitration_id=0x181, is_extended_id=False, is_remote_frame=True, dlc=4),
            can.Message(arbitration_id=0x20000004, is_extended_id=True, is_error_frame=True),
            msg(0x7FF, b""),
        ]
        for f in frames:
            tx.send(f)
        got = [rx.recv(1.0) for _ in frames]
        for f, g in zip(frames, got):
            assert g.equals(f, timestamp_delta=None, check_channel=False, check_direction=False), (f, g)

    def test_fd_frames(self, interface, open_bus):
        ch = unique_channel()
        tx = open_bus(interface, ch, protocol=can.CanProtocol.CAN_FD)
        rx = open_bus(interface, ch, protocol=can.CanProtocol.CAN_FD)
        assert tx.protocol is can.CanProtocol.CAN_FD
        payload = bytes(range(64))
        tx.send(can.Message(arbitration_id=0x181, is_extended_id=False, is_fd=True, bitrate_switch=True,
                            error_state_indicator=True, data=payload))
        got = rx.recv(1.0)
        assert (got.is_fd, got.bitrate_switch, got.error_state_indicator, got.dlc, bytes(got.data)) == \
            (True, True, True, 64, payload)

    def test_a_received_frame_is_stamped_with_the_time_it_was_sent(self, interface, open_bus):
        """python-can: ``Message.timestamp`` is when the frame was received (epoch seconds); a
        can.Logger writes it.  A fresh Message has 0.0, which must not reach the receiver."""
        ch = unique_channel()
        tx, rx = open_bus(interface, ch), open_bus(interface, ch)
        t0 = time.time()
        tx.send(msg(0x181, b"\x01"))  # timestamp 0.0, as can.Message() makes it
        t1 = time.time()
        assert t0 <= rx.recv(1.0).timestamp <= t1

    def test_notifier_buffered_reader_and_log_writers(self, interface, open_bus, tmp_path):
        """A python-can Notifier feeding a BufferedReader and BLF/ASC writers: every kind of
        frame arrives once, in order, and the BLF file keeps each frame's receipt time."""
        ch = "inproc-test-logged"  # no digits: the writers turn trailing digits into a channel number
        tx, rx = open_bus(interface, ch), open_bus(interface, ch)
        frames = [msg(0x181, b"\x01\x02"), msg(0x1ABCDEF0, bytes(8), is_extended_id=True),
                  can.Message(arbitration_id=0x181, is_extended_id=False, is_fd=True, bitrate_switch=True,
                              data=bytes(range(64))),
                  can.Message(arbitration_id=0x7FF, is_extended_id=False, is_remote_frame=True, dlc=3),
                  can.Message(arbitration_id=0x20000004, is_extended_id=True, is_error_frame=True, data=bytes(8))]
        reader = can.BufferedReader()
        writers = [can.Logger(tmp_path / "bus.blf"), can.Logger(tmp_path / "bus.asc")]
        notifier = can.Notifier(rx, [reader, *writers], timeout=0.05)
        t0 = time.time()
        try:
            for f in frames:
                tx.send(f)
            got = [reader.get_message(1.0) for _ in frames]
            t1 = time.time()
        finally:
            notifier.stop()  # also stops (closes) the writers
        assert reader.get_message(0) is None

        def same(a, b):
            return a is not None and a.equals(b, timestamp_delta=None, check_channel=False, check_direction=False)

        assert all(same(g, f) for g, f in zip(got, frames)), got
        for name in ("bus.blf", "bus.asc"):
            back = list(can.LogReader(tmp_path / name))
            assert len(back) == len(frames), (name, back)
            # the formats keep an error frame's flag, not its SocketCAN-style ID
            assert all(same(b, f) for b, f in zip(back[:-1], frames[:-1])) and back[-1].is_error_frame, (name, back)
        blf_times = [m.timestamp for m in can.LogReader(tmp_path / "bus.blf")]
        assert all(t0 - 0.01 <= t <= t1 + 0.01 for t in blf_times), (t0, blf_times, t1)  # BLF: 10 µs steps

    def test_empty_poll_returns_none_and_a_timeout_waits(self, interface, open_bus):
        rx = open_bus(interface, unique_channel())
        assert rx.recv(0) is None
        assert rx.recv(0.0) is None
        t0 = time.monotonic()
        assert rx.recv(0.05) is None
        elapsed = time.monotonic() - t0
        assert 0.05 * 0.95 <= elapsed < SANITY_S  # it did wait the timeout, and returned

    def test_a_waiting_reader_is_woken_by_a_send(self, interface, open_bus):
        ch = unique_channel()
        tx, rx = open_bus(interface, ch), open_bus(interface, ch)
        got = []
        reader = threading.Thread(target=lambda: got.append(rx.recv(LONG_S)), daemon=True)
        reader.start()
        time.sleep(0.05)  # let the reader block (if it has not yet, it finds the frame queued)
        tx.send(msg(0x181, b"\x42"))
        reader.join(SANITY_S)
        assert not reader.is_alive(), "the send did not wake the waiting reader"
        assert got and got[0] is not None and bytes(got[0].data) == b"\x42"  # a frame, not a timeout

    def test_frames_from_another_thread_arrive_complete_and_in_order(self, interface, open_bus):
        ch = unique_channel()
        tx, rx = open_bus(interface, ch), open_bus(interface, ch)
        n = 5000

        def send_all():
            for k in range(n):
                tx.send(msg(0x100, k.to_bytes(2, "little")), timeout=1.0)

        sender = threading.Thread(target=send_all)
        sender.start()
        seen = []
        while len(seen) < n:
            m = rx.recv(SANITY_S)
            if m is None:
                break
            seen.append(int.from_bytes(m.data, "little"))
        sender.join(SANITY_S)
        assert seen == list(range(n))

    def test_full_bounded_queue_makes_send_raise_after_its_timeout(self, interface, open_bus):
        ch = unique_channel()
        tx = open_bus(interface, ch)
        rx = open_bus(interface, ch, rx_queue_size=2)
        tx.send(msg(0x100, b"\x00"), timeout=0.05)
        tx.send(msg(0x100, b"\x01"), timeout=0.05)
        t0 = time.monotonic()
        with pytest.raises(can.CanOperationError):
            tx.send(msg(0x100, b"\x02"), timeout=0.05)
        assert time.monotonic() - t0 >= 0.05 * 0.95  # it waited for room first
        with pytest.raises(can.CanOperationError):
            tx.send(msg(0x100, b"\x03"), timeout=0)
        assert [bytes(m.data) for m in drain(rx, 0.05)] == [b"\x00", b"\x01"]

    def test_a_full_receiver_does_not_starve_the_others(self, interface, open_bus):
        ch = unique_channel()
        tx = open_bus(interface, ch)
        full = open_bus(interface, ch, rx_queue_size=1)
        free = open_bus(interface, ch)
        tx.send(msg(0x100, b"\x00"), timeout=0.01)
        with pytest.raises(can.CanOperationError):
            tx.send(msg(0x100, b"\x01"), timeout=0.01)
        assert [bytes(m.data) for m in drain(free, 0.05)] == [b"\x00", b"\x01"]
        assert [bytes(m.data) for m in drain(full, 0.05)] == [b"\x00"]

    def test_a_blocked_sender_proceeds_when_the_reader_makes_room(self, interface, open_bus):
        ch = unique_channel()
        tx = open_bus(interface, ch, max_send_timeout=LONG_S)  # virtual ignores the argument
        rx = open_bus(interface, ch, rx_queue_size=1)
        tx.send(msg(0x100, b"\x00"), timeout=0)
        errors = []

        def send_second():
            try:
                tx.send(msg(0x100, b"\x01"), timeout=LONG_S)
            except can.CanError as exc:  # pragma: no cover - the failure being tested for
                errors.append(exc)

        sender = threading.Thread(target=send_second, daemon=True)
        sender.start()
        time.sleep(0.05)  # let the sender block on the full queue
        assert bytes(rx.recv(1.0).data) == b"\x00"
        sender.join(SANITY_S)
        assert not sender.is_alive(), "taking a frame did not wake the blocked sender"
        assert errors == []
        assert bytes(rx.recv(1.0).data) == b"\x01"

    def test_filters(self, interface, open_bus):
        ch = unique_channel()
        tx = open_bus(interface, ch)
        rx = open_bus(interface, ch, can_filters=[
            {"can_id": 0x180, "can_mask": 0x7F0, "extended": False},  # 0x180..0x18F, standard only
            {"can_id": 0x1ABCDE00, "can_mask": 0x1FFFFF00},           # either kind
        ])
        sent = [(0x181, False), (0x201, False), (0x18F, False), (0x181, True), (0x1ABCDE42, True),
                (0x190, False), (0x1ABCDEFF, True)]
        for can_id, ext in sent:
            tx.send(can.Message(arbitration_id=can_id, is_extended_id=ext, data=b"\x01"))
        got = [(m.arbitration_id, m.is_extended_id) for m in drain(rx)]
        assert got == [(0x181, False), (0x18F, False), (0x1ABCDE42, True), (0x1ABCDEFF, True)]
        rx.set_filters(None)
        tx.send(msg(0x201))
        assert [m.arbitration_id for m in drain(rx)] == [0x201]

    def test_shutdown_leaves_the_channel(self, interface, open_bus):
        ch = unique_channel()
        tx, a, b = open_bus(interface, ch), open_bus(interface, ch), open_bus(interface, ch)
        assert members(interface, ch) == 3
        a.shutdown()
        a.shutdown()  # idempotent
        assert members(interface, ch) == 2
        tx.send(msg(0x181, b"\x05"))
        assert bytes(b.recv(1.0).data) == b"\x05"
        with pytest.raises(can.CanOperationError):
            a.send(msg())
        with pytest.raises(can.CanOperationError):
            a.recv(0)
        tx.shutdown()
        b.shutdown()
        assert ch not in registry(interface)

    def test_a_bus_dropped_without_shutdown_leaves_the_channel(self, interface, caplog):
        """A forgotten bus is shut down when collected (python-can's warning says so), so it
        neither keeps the channel alive nor fills a queue nobody reads: a bounded one would
        make every sender on the channel wait and raise."""
        import gc

        ch = unique_channel()
        tx = can.Bus(interface=interface, channel=ch, ignore_config=True)
        other = can.Bus(interface=interface, channel=ch, ignore_config=True)
        try:
            forgotten = can.Bus(interface=interface, channel=ch, ignore_config=True, rx_queue_size=2)
            assert members(interface, ch) == 3
            del forgotten
            gc.collect()
            assert members(interface, ch) == 2
            assert "not properly shut down" in caplog.text
            for i in range(5):  # more than the dropped bus's queue held
                tx.send(msg(0x181, bytes([i])), timeout=0.05)
            assert [bytes(m.data) for m in drain(other, 0.05)] == [bytes([i]) for i in range(5)]
        finally:
            tx.shutdown()
            other.shutdown()
        assert ch not in registry(interface)

    @pytest.mark.parametrize("flt", [
        {"can_id": 0x181, "can_mask": 0x7FF, "extended": None},
        {"can_id": 0x181, "can_mask": 0x7FF, "extended": 1},
        {"can_id": 0x181, "can_mask": 0x7FF, "extended": 0},
        {"can_id": 0x181, "can_mask": 0x7FF},
        {"can_id": 0x1181, "can_mask": 0x0FF},
        {"can_id": 0x181, "can_mask": 0},
    ], ids=repr)
    def test_filters_match_as_busabc_says(self, interface, open_bus, flt):
        """The match rule is ``BusABC._matches_filters``'s, including its corners (a present
        ``extended`` must equal the frame's kind, so ``None`` matches nothing; an id outside
        the mask)."""
        ch = unique_channel()
        tx = open_bus(interface, ch)
        rx = open_bus(interface, ch, can_filters=[flt])
        frames = [msg(can_id, bytes([i]), is_extended_id=ext)
                  for i, (can_id, ext) in enumerate([(0x181, False), (0x181, True), (0x281, False), (0x7FF, False),
                                                     (0x1ABCD181, True)])]
        expected = [bytes(m.data) for m in frames if rx._matches_filters(m)]
        for m in frames:
            tx.send(m)
        assert [bytes(m.data) for m in drain(rx, 0.05)] == expected

    def test_a_negative_recv_timeout_is_refused(self, interface, open_bus):
        ch = unique_channel()
        tx, rx = open_bus(interface, ch), open_bus(interface, ch)
        with pytest.raises(ValueError, match="timeout"):
            rx.recv(-1.0)
        tx.send(msg(0x181, b"\x07"))  # refused also when a frame is waiting, and the frame stays
        with pytest.raises(ValueError, match="timeout"):
            rx.recv(-0.5)
        assert bytes(rx.recv(1.0).data) == b"\x07"


# --- what only arcnn_inproc promises ----------------------------------------------------


def _exceptions_during(fn) -> list[str]:
    """Names of the exceptions raised (caught or not) in Python code while ``fn`` runs."""
    seen = []

    def tracer(frame, event, arg):
        if event == "exception":
            seen.append(arg[0].__name__)
        return tracer

    sys.settrace(tracer)
    try:
        fn()
    finally:
        sys.settrace(None)
    return seen


@pytest.mark.parametrize("interface, raises", [("virtual", True), (INPROC_INTERFACE, False)])
def test_an_empty_poll_raises_nothing_internally(interface, raises, open_bus):
    """VirtualBus raises and catches queue.Empty per empty poll (the tracer sees it); ours does not."""
    rx = open_bus(interface, unique_channel())
    names = _exceptions_during(lambda: rx.recv(0))
    assert ("Empty" in names) == raises, names
    if not raises:
        assert names == []


def test_no_clock_and_no_deepcopy_on_the_fast_path(monkeypatch, open_bus):
    """Send, a poll that finds a frame, an empty poll and a recv with a timeout that finds a
    frame queued read no clock and deep-copy nothing; only a recv that must wait reads one."""
    ch = unique_channel()
    # preserve_timestamps=True: send() keeps the sender's stamp instead of reading time.time()
    # (by default it stamps receipt, as virtual does; send_data, CanLink's path, never does).
    tx = open_bus(INPROC_INTERFACE, ch, preserve_timestamps=True)
    rx = open_bus(INPROC_INTERFACE, ch)

    def forbidden(*a, **k):
        raise AssertionError("called on the fast path")

    clock_reads = []
    monkeypatch.setattr(inproc, "_monotonic", lambda: clock_reads.append(1) or time.monotonic())
    monkeypatch.setattr(can.bus, "time", forbidden)     # BusABC.recv's time.time()
    monkeypatch.setattr("copy.deepcopy", forbidden)
    tx.send(msg(0x181, b"\x01"))
    tx.send(msg(0x182, b"\x02"))
    assert rx.recv(0).arbitration_id == 0x181
    assert rx.recv(1.0).arbitration_id == 0x182
    assert rx.recv(0) is None
    assert clock_reads == []
    assert rx.recv(0.01) is None
    assert clock_reads  # waiting is where the clock is read


def test_timestamps_kept_only_when_asked_and_send_data_reads_no_clock(open_bus):
    """``preserve_timestamps=True`` keeps the sender's timestamp (as on ``virtual``);
    ``send_data`` (CanLink's lockstep path) reads no clock unless ``preserve_timestamps=False``
    was asked for, and its frames then carry the clock's time."""
    ch = unique_channel()
    rx = open_bus(INPROC_INTERFACE, ch)
    kept = open_bus(INPROC_INTERFACE, ch, preserve_timestamps=True)
    kept.send(msg(timestamp=123.25))
    assert rx.recv(1.0).timestamp == 123.25

    def forbidden():
        raise AssertionError("send_data read the clock")

    default = open_bus(INPROC_INTERFACE, ch, timestamp_clock=forbidden)
    default.send_data(0x181, b"\x01")
    assert rx.recv(1.0).timestamp == 0.0
    stamped = open_bus(INPROC_INTERFACE, ch, preserve_timestamps=False, timestamp_clock=lambda: 7.5)
    stamped.send(msg(timestamp=123.25))
    stamped.send_data(0x181, b"\x01")
    assert [rx.recv(1.0).timestamp for _ in range(2)] == [7.5, 7.5]


def test_filters_act_on_delivery(open_bus):
    """A frame no filter accepts is never queued: recv(0) returns the wanted frame behind it
    (BusABC.recv with timeout 0 returns None at the first filtered frame) and the unwanted
    frames take no room in a bounded queue."""
    ch = unique_channel()
    tx = open_bus(INPROC_INTERFACE, ch)
    rx = open_bus(INPROC_INTERFACE, ch, rx_queue_size=1,
                  can_filters=[{"can_id": 0x181, "can_mask": 0x7FF, "extended": False}])
    for can_id in (0x701, 0x702, 0x181):
        tx.send(msg(can_id), timeout=0)  # would raise if 0x701 had filled the queue
    assert rx.recv(0).arbitration_id == 0x181
    assert rx.recv(0) is None


def test_send_with_no_timeout_never_blocks_for_ever(open_bus):
    """VirtualBus.send(timeout=None) on a full queue blocks for ever; ours waits max_send_timeout."""
    ch = unique_channel()
    tx = open_bus(INPROC_INTERFACE, ch, max_send_timeout=0.05)
    rx = open_bus(INPROC_INTERFACE, ch, rx_queue_size=1)
    tx.send(msg(), timeout=None)
    t0 = time.monotonic()
    with pytest.raises(can.CanOperationError, match="queue full"):
        tx.send(msg(), timeout=None)
    with pytest.raises(can.CanOperationError):
        tx.send(msg(), timeout=3600.0)  # capped as well
    assert time.monotonic() - t0 < SANITY_S
    assert len(drain(rx, 0.01)) == 1


def test_shutdown_wakes_a_blocked_reader(open_bus):
    rx = open_bus(INPROC_INTERFACE, unique_channel())
    outcome = []

    def read():
        try:
            outcome.append(rx.recv(None))
        except can.CanOperationError as exc:
            outcome.append(exc)

    reader = threading.Thread(target=read)
    reader.start()
    time.sleep(0.05)
    rx.shutdown()
    reader.join(SANITY_S)
    assert not reader.is_alive()
    assert len(outcome) == 1 and isinstance(outcome[0], can.CanOperationError)


def test_fd_argument_and_bad_arguments(open_bus):
    ch = unique_channel()
    assert open_bus(INPROC_INTERFACE, ch, fd=True).protocol is can.CanProtocol.CAN_FD
    assert open_bus(INPROC_INTERFACE, ch, bitrate=500_000).protocol is can.CanProtocol.CAN_20  # ignored, as by virtual
    with pytest.raises(ValueError, match="rx_queue_size"):
        InProcessBus(ch, rx_queue_size=-1)
    with pytest.raises(ValueError, match="max_send_timeout"):
        InProcessBus(ch, max_send_timeout=0)
    assert members(INPROC_INTERFACE, ch) == 2  # the refused ones did not join


def test_flush_tx_buffer_has_nothing_to_discard_and_refuses_a_closed_bus(open_bus):
    ch = unique_channel()
    a, b = open_bus(INPROC_INTERFACE, ch), open_bus(INPROC_INTERFACE, ch)
    a.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
    a.flush_tx_buffer()  # BusABC's (and virtual's) raise NotImplementedError
    got = b.recv(SANITY_S)
    assert got is not None and got.data == bytearray(b"\x01")  # the frame had left already
    a.shutdown()
    with pytest.raises(can.CanOperationError):
        a.flush_tx_buffer()


def test_detect_available_configs_lists_open_channels(open_bus):
    ch = unique_channel()
    open_bus(INPROC_INTERFACE, ch)
    configs = can.detect_available_configs(interfaces=[INPROC_INTERFACE])
    assert {"interface": INPROC_INTERFACE, "channel": ch} in configs


@pytest.mark.parametrize("interface", INTERFACES)
def test_detect_available_configs_offers_a_free_channel_too(interface, open_bus):
    """As virtual does: besides the open channels, one that no bus uses, so the list is never
    empty and ``can.Bus(**configs[-1])`` opens a bus of its own (a fresh process had [])."""
    taken = open_bus(interface, unique_channel())
    open_channels = set(registry(interface))
    configs = can.detect_available_configs(interfaces=[interface])
    free = [c for c in configs if c["channel"] not in open_channels]
    assert len(free) == 1 and free[0]["interface"] == interface, configs
    bus = open_bus(**{"channel": free[0]["channel"], "interface": interface})
    taken.send(msg())
    assert bus.recv(0.05) is None  # not shared with the open bus


def _outcome_in_thread(fn) -> tuple[bool, object]:
    """Run ``fn`` in a daemon thread: (finished within SANITY_S, its result or exception)."""
    out = []

    def run():
        try:
            out.append(fn())
        except Exception as exc:  # noqa: BLE001 - the outcome is what is looked at
            out.append(exc)

    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    worker.join(SANITY_S)
    return (not worker.is_alive()), (out[0] if out else None)


@pytest.mark.parametrize("timeout", [float("nan"), float("inf"), 1e10])
def test_a_send_timeout_that_is_not_a_plain_number_is_capped_like_none(timeout, open_bus):
    """NaN once made the wait for room spin for ever (``Condition.wait(nan)`` returns at once
    and ``nan <= 0`` never holds); inf and 1e10 are beyond what a lock can wait."""
    ch = unique_channel()
    tx = open_bus(INPROC_INTERFACE, ch, max_send_timeout=0.05)
    open_bus(INPROC_INTERFACE, ch, rx_queue_size=1)
    tx.send(msg(), timeout=0)
    finished, outcome = _outcome_in_thread(lambda: tx.send(msg(), timeout=timeout))
    assert finished, f"send(timeout={timeout}) on a full queue did not return"
    assert isinstance(outcome, can.CanOperationError) and "queue full" in str(outcome), outcome


@pytest.mark.parametrize("timeout", [float("inf"), 1e10])
def test_recv_with_a_timeout_beyond_what_a_lock_can_wait_waits_for_the_frame(timeout, open_bus):
    """``recv(math.inf)`` or ``recv(1e10)`` means "wait": it returns the frame sent later
    (``Condition.wait`` raises OverflowError beyond ``threading.TIMEOUT_MAX``; virtual does)."""
    ch = unique_channel()
    tx, rx = open_bus(INPROC_INTERFACE, ch), open_bus(INPROC_INTERFACE, ch)
    sender = threading.Timer(0.05, lambda: tx.send(msg(0x181, b"\x2a")))
    sender.start()
    finished, outcome = _outcome_in_thread(lambda: rx.recv(timeout))
    sender.join(SANITY_S)
    assert finished
    assert isinstance(outcome, can.Message) and bytes(outcome.data) == b"\x2a", outcome


def test_recv_with_a_nan_timeout_is_refused_instead_of_spinning(open_bus):
    rx = open_bus(INPROC_INTERFACE, unique_channel())
    finished, outcome = _outcome_in_thread(lambda: rx.recv(float("nan")))
    assert finished, "recv(nan) spun instead of returning"
    assert isinstance(outcome, ValueError) and "timeout" in str(outcome), outcome


def test_a_plain_receivers_messages_never_change_when_canlink_reuses_its_own(open_bus):
    """``spare`` reuse: only drivers.bus.CanLink hands Messages back, and only to its own bus.
    A python-can user on the same channel keeps every Message it received unchanged while a
    CanLink on another bus recycles the ones it took, and the two never share a Message."""
    from drivers.bus import BusConfig, open_link

    ch = unique_channel()
    cfg = BusConfig(interface=INPROC_INTERFACE, channel=ch)
    sender, reader = open_link(cfg), open_link(cfg)
    plain = open_bus(INPROC_INTERFACE, ch)
    held, seen_by_link = [], set()
    try:
        for k in range(200):
            assert sender.send(0x181, k.to_bytes(2, "little"))
            assert reader.recv(0.0) is not None
            seen_by_link.update(id(m) for m in reader.bus.spare)
            held.append(plain.recv(0))
        assert len(reader.bus.spare) > 0, "the CanLink recycled nothing: the test would see nothing"
        assert plain.spare == []
        assert [(m.arbitration_id, bytes(m.data)) for m in held] == \
            [(0x181, k.to_bytes(2, "little")) for k in range(200)]
        assert len({id(m) for m in held}) == len(held)
        assert not seen_by_link & {id(m) for m in held}
    finally:
        sender.close()
        reader.close()


def test_two_sender_threads_into_a_bounded_and_an_unbounded_reader_lose_nothing(open_bus):
    """The lock-free wake-up of send/recv under contention: two buses send from their own
    threads, one reader has an unbounded queue and one a queue of 4 (senders wait for room
    there), each reading in its own thread with a timeout.  Every frame of each sender
    arrives at both readers exactly once and in that sender's order."""
    ch = unique_channel()
    n = 20_000
    senders = [open_bus(INPROC_INTERFACE, ch, max_send_timeout=LONG_S) for _ in range(2)]
    readers = [open_bus(INPROC_INTERFACE, ch), open_bus(INPROC_INTERFACE, ch, rx_queue_size=4)]
    seen = [{0x100: [], 0x101: []} for _ in readers]
    errors = []

    def send_all(k):
        bus = senders[k]
        try:
            for i in range(n):
                bus.send(msg(0x100 + k, i.to_bytes(3, "little")), timeout=LONG_S)
        except can.CanError as exc:  # pragma: no cover - the failure being tested for
            errors.append(exc)

    def read_all(j):
        got = seen[j]
        for _ in range(2 * n):
            m = readers[j].recv(SANITY_S)
            if m is None:
                return
            got[m.arbitration_id].append(int.from_bytes(m.data, "little"))

    threads = [threading.Thread(target=send_all, args=(k,)) for k in range(2)]
    threads += [threading.Thread(target=read_all, args=(j,)) for j in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(2 * LONG_S)
    assert not any(t.is_alive() for t in threads)
    assert errors == []
    for got in seen:
        assert got[0x100] == list(range(n)) and got[0x101] == list(range(n))
    assert all(r.recv(0) is None for r in readers)
