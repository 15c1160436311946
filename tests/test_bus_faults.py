"""Issue 9 item 5: bus faults that are real.

SocketCAN error frames, as python-can delivers them (``is_error_frame`` with
the linux/can/error.h class bits in ``arbitration_id``, details in ``data``),
are fed through python-can's virtual bus into the very links of a lockstep
rig; nothing is monkeypatched.  The link decodes them into its error state,
and the controller node maps that to BUS_OFF (11) and BUS_ERROR (10).
"""
from __future__ import annotations

import uuid

import can
import pytest

from drivers import DriverConfigError
from drivers import bus as busmod
from drivers.bus import BusConfig, CanLink, _bus_kwargs, open_link
from faultinject import (ARM_AFTER, CAN_ERR_ACK, CAN_ERR_BUSERROR, CAN_ERR_BUSOFF, CAN_ERR_CNT, CAN_ERR_CRTL,
                         CAN_ERR_CRTL_ACTIVE, CAN_ERR_CRTL_RX_WARNING, CAN_ERR_CRTL_TX_PASSIVE, CAN_ERR_PROT,
                         CAN_ERR_RESTARTED, CAN_ERR_TX_TIMEOUT, Fault, State, armed_rig, cycles_until, error_frame,
                         latched)

# The link's state values (looked up late: the module must import on a driver without them).
ERROR_ACTIVE, ERROR_WARNING, ERROR_PASSIVE, BUS_OFF = 0, 1, 2, 3


def test_driver_constants_are_the_kernels():
    for name in ("CAN_ERR_TX_TIMEOUT", "CAN_ERR_CRTL", "CAN_ERR_PROT", "CAN_ERR_ACK", "CAN_ERR_BUSOFF",
                 "CAN_ERR_BUSERROR", "CAN_ERR_RESTARTED", "CAN_ERR_CNT", "CAN_ERR_CRTL_RX_WARNING",
                 "CAN_ERR_CRTL_TX_PASSIVE", "CAN_ERR_CRTL_ACTIVE"):
        import faultinject
        assert getattr(busmod, name) == getattr(faultinject, name), name
    assert (busmod.ERROR_ACTIVE, busmod.ERROR_WARNING, busmod.ERROR_PASSIVE, busmod.BUS_OFF) == (0, 1, 2, 3)


class QueueBus(can.BusABC):
    """A fake python-can bus under CanLink: hands out queued messages; ``state`` must never be read."""

    def __init__(self, messages):
        self.queue = list(messages)
        self.state_reads = 0
        super().__init__(channel="fake")

    def _recv_internal(self, timeout):
        return (self.queue.pop(0) if self.queue else None), False

    def send(self, msg, timeout=None):
        pass

    @property
    def state(self):
        self.state_reads += 1
        return can.BusState.ACTIVE


_open_fakes: list[CanLink] = []


def fake_link(messages) -> tuple[CanLink, QueueBus]:
    bus = QueueBus(messages)
    link = CanLink(bus, BusConfig(), None)
    _open_fakes.append(link)
    return link, bus


@pytest.fixture(autouse=True)
def close_fakes():
    yield
    while _open_fakes:
        _open_fakes.pop().close()


def drained(link: CanLink) -> None:
    while link.recv(0.0) is not None:
        pass


def test_error_frames_set_the_link_error_state():
    data = bytearray(8)
    data[6], data[7] = 130, 7
    msgs = [
        error_frame(CAN_ERR_CRTL, crtl=CAN_ERR_CRTL_RX_WARNING),
        error_frame(CAN_ERR_CRTL, crtl=CAN_ERR_CRTL_TX_PASSIVE),
        can.Message(arbitration_id=CAN_ERR_CRTL | CAN_ERR_CNT, is_error_frame=True, is_extended_id=False,
                    data=bytes([0, CAN_ERR_CRTL_TX_PASSIVE, 0, 0, 0, 0, 130, 7])),
        error_frame(CAN_ERR_BUSOFF),
        error_frame(CAN_ERR_CRTL, crtl=0x01),  # RX overflow only: no state change, still bus-off
        error_frame(CAN_ERR_RESTARTED),
        error_frame(CAN_ERR_CRTL, crtl=CAN_ERR_CRTL_ACTIVE),
    ]
    link, bus = fake_link([])
    seen = []
    for m in msgs:
        bus.queue.append(m)
        assert link.recv(0.0) is None  # error frames are never returned as data
        seen.append(link.error_state)
    assert seen == [ERROR_WARNING, ERROR_PASSIVE, ERROR_PASSIVE, BUS_OFF, BUS_OFF, ERROR_ACTIVE, ERROR_ACTIVE]
    assert (link.tx_error_count, link.rx_error_count) == (130, 7)
    assert link.rx_error_frames == len(msgs)
    assert (link.err_controller, link.err_bus_off, link.err_restarted) == (5, 1, 1)
    assert link.bus_errors == 0  # none of these is a bus error
    assert bus.state_reads == 0  # decoded, not polled


def test_bus_off_and_passive_are_attribute_reads_of_the_decoded_state():
    link, bus = fake_link([error_frame(CAN_ERR_CRTL, crtl=CAN_ERR_CRTL_TX_PASSIVE)])
    assert not link.bus_off and not link.error_passive and link.state == "active"
    drained(link)
    assert link.error_passive and not link.bus_off and link.state == "passive"
    bus.queue.append(error_frame(CAN_ERR_BUSOFF | CAN_ERR_CRTL, crtl=CAN_ERR_CRTL_TX_PASSIVE))
    drained(link)
    assert link.bus_off and link.state == "bus_off"  # bus-off wins over the passive report in the same frame
    assert bus.state_reads == 0


@pytest.mark.parametrize("classes, counter", [
    (CAN_ERR_PROT | CAN_ERR_BUSERROR, "err_bus_error"),
    (CAN_ERR_ACK, "err_no_ack"),
    (CAN_ERR_TX_TIMEOUT, "err_tx_timeout"),
])
def test_bus_error_classes_are_counted(classes, counter):
    link, _ = fake_link([error_frame(classes) for _ in range(7)] + [
        can.Message(arbitration_id=0x181, data=b"\x01", is_extended_id=False)])
    assert link.recv(0.0)[0] == 0x181  # data behind the error frames still comes through
    assert link.bus_errors == 7 and getattr(link, counter) == 7
    assert link.error_state == ERROR_ACTIVE
    assert link.stats()["bus_errors"] == 7


def test_socketcan_requests_error_frames():
    kw = _bus_kwargs(BusConfig(interface="socketcan", channel="can0"), None)
    assert kw["ignore_rx_error_frames"] is False
    with pytest.raises(DriverConfigError, match="kwargs.ignore_rx_error_frames"):
        BusConfig(interface="socketcan", channel="can0", kwargs={"ignore_rx_error_frames": True})


def test_error_frames_cross_a_virtual_bus_into_a_link():
    ch = f"arcnn-test-{uuid.uuid4().hex[:12]}"
    raw = can.Bus(interface="virtual", channel=ch, ignore_config=True)
    try:
        with open_link(BusConfig(channel=ch), rx_ids=[0x181]) as link:
            raw.send(error_frame(CAN_ERR_CRTL, crtl=CAN_ERR_CRTL_TX_PASSIVE))
            raw.send(error_frame(CAN_ERR_BUSOFF))
            assert link.recv(0.2) is None
            assert link.bus_off and link.rx_error_frames == 2
    finally:
        raw.shutdown()


# --- the controller node maps them to faults, in lockstep ------------------------------------


def assert_safe(rig):
    command, enable = rig.valve_frames[-1]
    assert enable == 0.0 and command == pytest.approx(rig.cfg.supervisor.safe_command_v)


def measure_bus_off(cfg) -> int:
    with armed_rig(cfg) as rig:
        rig.injector.send(error_frame(CAN_ERR_BUSOFF))
        n = cycles_until(rig, latched(rig), 10)
        assert n is not None, "bus-off error frame did not latch a fault"
        assert rig.supervisor.fault == Fault.BUS_OFF
        assert_safe(rig)
        # Bus restarted: the state clears, but the fault stays latched until reset.
        rig.injector.send(error_frame(CAN_ERR_RESTARTED))
        for _ in range(5):
            rig.step()
        assert not rig.ctrl_link.bus_off and rig.supervisor.state == State.FAULT
        rig.supervisor.request_reset()
        for _ in range(ARM_AFTER + 5):
            rig.step()
        assert rig.supervisor.armed
        return n


def test_bus_off_error_frame_latches_bus_off(rig_cfg):
    assert measure_bus_off(rig_cfg) == 1


def test_error_passive_latches_bus_error(rig_cfg):
    with armed_rig(rig_cfg) as rig:
        rig.injector.send(error_frame(CAN_ERR_CRTL, crtl=CAN_ERR_CRTL_TX_PASSIVE))
        n = cycles_until(rig, latched(rig), 10)
        assert n == 1
        assert rig.supervisor.fault == Fault.BUS_ERROR
        assert_safe(rig)


def test_error_warning_alone_is_no_fault(rig_cfg):
    with armed_rig(rig_cfg) as rig:
        rig.injector.send(error_frame(CAN_ERR_CRTL, crtl=CAN_ERR_CRTL_RX_WARNING))
        assert cycles_until(rig, latched(rig), 50) is None
        assert rig.ctrl_link.error_state == ERROR_WARNING


@pytest.mark.parametrize("classes", [CAN_ERR_PROT | CAN_ERR_BUSERROR, CAN_ERR_ACK, CAN_ERR_TX_TIMEOUT])
def test_bus_error_rate_latches_bus_error(rig_cfg, classes):
    """One error frame a cycle: BUS_ERROR once bus_error_frames fall in the window."""
    with armed_rig(rig_cfg, supervisor={"bus_error_frames": 6, "bus_error_window_s": 0.05}) as rig:
        n = cycles_until(rig, latched(rig), 100, before_each=lambda i: rig.injector.send(error_frame(classes)))
        assert n == 6
        assert rig.supervisor.fault == Fault.BUS_ERROR
        assert_safe(rig)


def test_bus_errors_below_the_rate_are_no_fault(rig_cfg):
    """5 errors per 50 ms window (one every 10 cycles) stay under 6: no fault in 500 cycles."""
    with armed_rig(rig_cfg, supervisor={"bus_error_frames": 6, "bus_error_window_s": 0.05}) as rig:
        def sometimes(i):
            if i % 10 == 0:
                rig.injector.send(error_frame(CAN_ERR_PROT | CAN_ERR_BUSERROR))
        assert cycles_until(rig, latched(rig), 500, before_each=sometimes) is None
        assert rig.ctrl_link.bus_errors == 50


def test_a_burst_of_bus_errors_latches_in_one_cycle(rig_cfg):
    with armed_rig(rig_cfg) as rig:
        for _ in range(rig_cfg.supervisor.bus_error_frames):
            rig.injector.send(error_frame(CAN_ERR_ACK))
        assert cycles_until(rig, latched(rig), 5) == 1
        assert rig.supervisor.fault == Fault.BUS_ERROR


def test_bus_error_keys_are_range_checked():
    from runtime.config.schema import build
    from runtime.errors import ConfigError
    from runtime.config import Config

    for key, value in (("bus_error_frames", 0), ("bus_error_window_s", 0.0), ("bus_error_window_s", 11.0)):
        with pytest.raises(ConfigError, match=f"supervisor.{key}"):
            build(Config, {"supervisor": {key: value}})
    with pytest.raises(ConfigError, match="supervisor.bus_error_window_s.*shorter than one loop period"):
        build(Config, {"supervisor": {"bus_error_window_s": 1e-4}})
