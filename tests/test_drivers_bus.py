"""CanLink over python-can (drivers/bus.py): virtual and arcnn_inproc back to back, socketcan on vcan0, bus load."""
from __future__ import annotations

import socket
import time
import uuid

import can
import pytest

from drivers import BusLoadError, BusOpenError, DriverConfigError
from drivers.bus import (
    BusConfig,
    bus_load_pct,
    check_bus_load,
    frame_bits,
    live_links,
    open_link,
)
from drivers.e2e import OK, OK_SYNC, E2EChecker
from runtime.frames import load_frames


def unique_channel() -> str:
    return f"arcnn-test-{uuid.uuid4().hex[:12]}"


def socketcan_unavailable_reason(channel: str = "vcan0") -> str | None:
    """Why socketcan on ``channel`` cannot be tested here, or None if it can."""
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN"
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        return f"the kernel has no SocketCAN (socket(AF_CAN, SOCK_RAW, CAN_RAW) failed: {exc})"
    try:
        try:
            socket.if_nametoindex(channel)
        except OSError:
            return f"no {channel} interface (modprobe vcan; ip link add dev {channel} type vcan; ip link set up {channel})"
        try:
            s.bind((channel,))
        except OSError as exc:
            return f"cannot bind a CAN_RAW socket to {channel}: {exc}"
    finally:
        s.close()
    return None


@pytest.fixture(scope="module")
def layout():
    return load_frames()


# --- back to back ------------------------------------------------------------------------


class BackToBackVirtual:
    """Two links on one channel exchanging frames; subclasses rerun it on other interfaces."""

    INTERFACE = "virtual"
    CHANNEL: str | None = None  # None: a fresh unique channel per test
    TIMEOUT_S = 1.0

    @pytest.fixture()
    def cfg(self):
        return BusConfig(interface=self.INTERFACE, channel=self.CHANNEL or unique_channel(), send_timeout_s=0.1)

    def test_exchange_with_monotonic_receipt_stamps(self, cfg, layout):
        pos, vlv = layout["position"], layout["valve"]
        with open_link(cfg, rx_ids=[vlv.can_id]) as emulator, open_link(cfg, rx_ids=[pos.can_id]) as controller:
            chk = E2EChecker.for_codec(pos)
            stamps = []
            for k in range(200):
                t_send = time.monotonic_ns()
                assert emulator.send(pos.can_id, pos.encode((k * 1e-4, 0.01), k))
                got = controller.recv(self.TIMEOUT_S)
                assert got is not None, f"frame {k} not received"
                can_id, data, t_rx = got
                assert can_id == pos.can_id and isinstance(data, bytes)
                assert t_send <= t_rx <= time.monotonic_ns()
                assert chk.check(data, t_rx) == (OK_SYNC if k == 0 else OK)
                assert pos.decode(data)[0] == pytest.approx(k * 1e-4, abs=1e-6)
                stamps.append(t_rx)
                assert controller.send(vlv.can_id, vlv.encode((0.5, 1), k))
                back = emulator.recv(self.TIMEOUT_S)
                assert back is not None and back[0] == vlv.can_id and vlv.decode(back[1]) == (0.5, 1.0)
            assert stamps == sorted(stamps)
            assert emulator.tx_frames == controller.tx_frames == 200
            assert emulator.rx_frames == controller.rx_frames == 200
            assert emulator.tx_errors == controller.tx_errors == 0
            assert controller.state == "active" and not controller.bus_off

    def test_foreign_ids_are_filtered(self, cfg, layout):
        with open_link(cfg) as tx, open_link(cfg, rx_ids=[0x181, 0x182]) as rx:
            for can_id in (0x201, 0x181, 0x700, 0x182, 0x080):
                assert tx.send(can_id, b"\x01\x02")
            got = [rx.recv(self.TIMEOUT_S) for _ in range(2)]
            assert [g[0] for g in got] == [0x181, 0x182]
            assert rx.recv(0.05) is None

    def test_recv_times_out_and_polls(self, cfg):
        with open_link(cfg, rx_ids=[0x10]) as rx:
            t0 = time.monotonic()
            assert rx.recv(0.05) is None
            assert 0.04 <= time.monotonic() - t0 < 1.0
            t0 = time.monotonic()
            assert rx.recv(0.0) is None
            assert time.monotonic() - t0 < 0.9  # a poll does not wait (generous: host stalls reach 300 ms)

    def test_drain(self, cfg):
        with open_link(cfg) as tx, open_link(cfg) as rx:
            for i in range(5):
                tx.send(0x100 + i, bytes([i]))
            time.sleep(0.02)
            seen = []
            assert rx.drain(lambda cid, data, t: seen.append((cid, data)), max_frames=3) == 3
            assert rx.drain(lambda cid, data, t: seen.append((cid, data)), max_frames=10) == 2
            assert seen == [(0x100 + i, bytes([i])) for i in range(5)]


class InProcessBackToBack(BackToBackVirtual):
    """The back-to-back tests plus those only in-process interfaces can run."""

    def test_send_timeout_is_honoured(self):
        ch = unique_channel()
        with open_link(BusConfig(interface=self.INTERFACE, channel=ch)) as tx, \
                open_link(BusConfig(interface=self.INTERFACE, channel=ch, kwargs={"rx_queue_size": 1})) as rx:
            assert tx.send(0x100, b"\x00", timeout_s=0.05)  # fills rx's queue
            t0 = time.monotonic()
            assert tx.send(0x100, b"\x01", timeout_s=0.05) is False  # the bus blocks, then raises
            elapsed = time.monotonic() - t0
            assert 0.04 <= elapsed < 0.9
            assert tx.tx_errors == 1 and tx.tx_frames == 1
            assert isinstance(tx.last_tx_error, can.CanOperationError)
            t0 = time.monotonic()
            assert tx.send(0x100, b"\x02") is False  # default: cfg.send_timeout_s = 1 ms
            assert time.monotonic() - t0 < 0.9  # not python-can's 1 s cap: the configured timeout
            assert rx.recv(0.1)[1] == b"\x00"

    def test_error_and_remote_frames_are_skipped_and_counted(self):
        ch = unique_channel()
        raw = can.Bus(interface=self.INTERFACE, channel=ch, ignore_config=True)
        try:
            with open_link(BusConfig(interface=self.INTERFACE, channel=ch)) as rx:
                raw.send(can.Message(is_error_frame=True, arbitration_id=0x20000004, is_extended_id=True))
                raw.send(can.Message(arbitration_id=0x181, is_remote_frame=True, is_extended_id=False))
                raw.send(can.Message(arbitration_id=0x181, is_extended_id=True, data=b"\x01"))
                raw.send(can.Message(arbitration_id=0x181, is_extended_id=False, data=b"\x07"))
                assert rx.recv(0.5) == (0x181, b"\x07", pytest.approx(time.monotonic_ns(), abs=5e8))
                assert (rx.rx_error_frames, rx.rx_ignored, rx.rx_frames) == (1, 2, 1)
        finally:
            raw.shutdown()

    def test_send_and_recv_on_a_closed_link_do_not_raise(self):
        link = open_link(BusConfig(interface=self.INTERFACE, channel=unique_channel()))
        link.close()
        link.close()  # idempotent
        assert link.send(0x100, b"") is False and link.tx_errors == 1
        assert link.recv(0.01) is None and link.rx_errors == 1

    def test_the_leak_fixture_sees_open_links(self):
        link = open_link(BusConfig(interface=self.INTERFACE, channel=unique_channel()))
        assert link in live_links()
        link.close()
        assert link not in live_links()


class TestBackToBackVirtual(InProcessBackToBack):
    INTERFACE = "virtual"


class TestBackToBackInproc(InProcessBackToBack):
    """The same node-level tests on our own in-process bus (drivers/inproc.py)."""

    INTERFACE = "arcnn_inproc"


class TestBackToBackSocketcan(BackToBackVirtual):
    """The same back-to-back tests on SocketCAN's vcan0, where the kernel has it."""

    INTERFACE = "socketcan"
    CHANNEL = "vcan0"

    @pytest.fixture(autouse=True)
    def _need_vcan(self):
        reason = socketcan_unavailable_reason(self.CHANNEL)
        if reason:
            pytest.skip(f"socketcan on {self.CHANNEL} not testable: {reason}")


def test_socketcan_open_failure_is_reported_with_interface_and_channel():
    if socketcan_unavailable_reason("vcan0") is None:
        pytest.skip("SocketCAN is available; the failure path is not reachable with vcan0")
    with pytest.raises(BusOpenError, match=r"interface='socketcan' channel='vcan0'"):
        open_link(BusConfig(interface="socketcan", channel="vcan0"))


# --- configuration -----------------------------------------------------------------------


def test_bus_config_defaults_and_schema():
    from runtime.config.schema import build, validate_defaults

    validate_defaults(BusConfig)
    cfg = build(BusConfig, {"interface": "socketcan", "channel": "can0", "bitrate": 500000,
                            "send_timeout_s": "2e-3", "kwargs": {"local_loopback": False}}, "bus")
    assert (cfg.interface, cfg.bitrate, cfg.send_timeout_s, cfg.kwargs) == ("socketcan", 500000, 2e-3, {"local_loopback": False})
    with pytest.raises(ValueError, match="bus.interface"):
        build(BusConfig, {"interface": "vritual"}, "bus")
    with pytest.raises(ValueError, match="bus.send_timeout_s"):
        build(BusConfig, {"send_timeout_s": 0}, "bus")
    with pytest.raises(ValueError, match="bus.bus_load_limit_pct"):
        build(BusConfig, {"bus_load_limit_pct": 120}, "bus")


@pytest.mark.parametrize("kwargs, key", [
    ({"data_bitrate": 2_000_000}, "data_bitrate"),
    ({"fd": True, "data_bitrate": 500_000}, "data_bitrate"),
    ({"interface": "udp_multicast", "receive_own_messages": True}, "receive_own_messages"),
    ({"kwargs": {"bitrate": 5}}, "kwargs.bitrate"),
    ({"kwargs": {"can_filters": []}}, "kwargs.can_filters"),
    ({"channel": ""}, "channel"),
])
def test_bus_config_cross_field_rules(kwargs, key):
    with pytest.raises(DriverConfigError) as info:
        BusConfig(**kwargs)
    assert info.value.key_path == key
    assert isinstance(info.value, ValueError)


def test_args_passed_to_python_can(monkeypatch):
    seen = {}

    def fake_bus(**kw):
        seen.update(kw)
        raise can.CanInitializationError("no hardware")

    monkeypatch.setattr(can, "Bus", fake_bus)
    with pytest.raises(BusOpenError, match=r"interface='pcan' channel='PCAN_USBBUS1'.*no hardware"):
        open_link(BusConfig(interface="pcan", channel="PCAN_USBBUS1", bitrate=500_000), rx_ids=[0x181])
    assert seen["ignore_config"] is True and seen["bitrate"] == 500_000 and seen["fd"] is False
    # Software-filtering backends get no python-can filters (see KERNEL_FILTERING) ...
    assert "can_filters" not in seen
    # ... socketcan gets kernel filters.
    seen.clear()
    with pytest.raises(BusOpenError):
        open_link(BusConfig(interface="socketcan", channel="x"), rx_ids=[0x181])
    assert seen["can_filters"] == [{"can_id": 0x181, "can_mask": 0x7FF, "extended": False}]
    for interface in ("virtual", "arcnn_inproc", "udp_multicast", "socketcan"):
        seen.clear()
        with pytest.raises(BusOpenError):
            open_link(BusConfig(interface=interface, channel="x"))
        assert "bitrate" not in seen and "data_bitrate" not in seen
        # udp_multicast defaults to fd=True otherwise; the in-process buses take FD as protocol
        assert ("fd" in seen) == (interface not in ("virtual", "arcnn_inproc"))
    for interface in ("virtual", "arcnn_inproc"):
        seen.clear()
        with pytest.raises(BusOpenError):
            open_link(BusConfig(interface=interface, channel="x", fd=True))
        assert seen["protocol"] is can.CanProtocol.CAN_FD and "fd" not in seen


def test_open_failures_become_bus_open_error():
    with pytest.raises(BusOpenError, match="not 11-bit"):
        open_link(BusConfig(channel=unique_channel()), rx_ids=[0x800])
    # BusConfig's choices are enforced by configschema.build; a direct instance reaches python-can.
    with pytest.raises(BusOpenError, match="interface='nonesuch' channel='arcnn0'.*not supported"):
        open_link(BusConfig(interface="nonesuch"))
    assert live_links() == []


# --- bus load ----------------------------------------------------------------------------


def test_frame_bits_worst_case_stuffing():
    assert frame_bits(8) == 135
    assert frame_bits(1) == 65
    assert frame_bits(0) == 55
    assert frame_bits(4) == 95


def test_default_layout_bus_load(layout):
    cfg = BusConfig()
    load = check_bus_load(layout, cfg)
    # 1 kHz: sync 85 (3 bytes with E2E) + position 135 + pressure 135 + valve 95 bits; 10 Hz: 2 x 135 bits.
    assert frame_bits(layout["sync"].dlc) == 85
    expected = (85 + 135 + 135 + 95) * 1000 + 2 * 135 * 10
    assert load == pytest.approx(100 * expected / 1_000_000)
    assert load == pytest.approx(45.27)
    assert bus_load_pct(layout, 1_000_000, {"position": 1000}) == pytest.approx(13.5)


def test_bus_load_above_the_limit_is_refused(layout):
    with pytest.raises(BusLoadError, match=r"90\.5% at 500000 bit/s exceeds bus_load_limit_pct 60%") as info:
        check_bus_load(layout, BusConfig(bitrate=500_000))
    assert info.value.load_pct == pytest.approx(90.54) and info.value.limit_pct == 60
    rates = {**layout.nominal_rates(), "position": 4000.0, "pressure": 4000.0}
    with pytest.raises(BusLoadError):
        check_bus_load(layout, BusConfig(), rates)
    assert check_bus_load(layout, BusConfig(bitrate=500_000, bus_load_limit_pct=95)) == pytest.approx(90.54)


@pytest.mark.parametrize("interface", ["virtual", "arcnn_inproc"])
def test_drain_reads_past_foreign_frames(interface):
    """python-can's software filter makes recv(0) return None at a filtered frame;
    the link must keep reading the wanted frames queued behind it."""
    ch = unique_channel()
    cfg = BusConfig(interface=interface, channel=ch)
    with open_link(cfg) as tx, open_link(cfg, rx_ids=[0x181, 0x182]) as rx:
        for can_id in (0x701, 0x181, 0x702, 0x701, 0x182):
            assert tx.send(can_id, bytes(8))
        got = []
        assert rx.drain(lambda i, d, t: got.append(i), 16) == 2
        assert got == [0x181, 0x182]
        assert rx.rx_foreign == 3
