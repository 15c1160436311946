"""The link contract (drivers/link.py): every link the nodes run on meets it, and the nodes cannot tell them apart."""
import pytest

from drivers.link import FakeLink, Link
from runtime.sim.lockstep import LockstepRig

from conftest import replace_path


def test_links_meet_the_protocol(rig_cfg):
    with LockstepRig(rig_cfg, "arcnn", 1) as rig:
        assert isinstance(rig.ctrl_link, Link) and isinstance(rig.emu_link, Link)
    a, b = FakeLink.pair()
    assert isinstance(a, Link) and isinstance(b, Link)
    assert not isinstance(object(), Link)


def test_fake_link_delivers_in_order_with_the_receivers_stamp_and_filter():
    t = [5]
    a, b = FakeLink.pair(lambda: t[0], rx_b={0x10})
    assert a.send(0x10, b"\x01") and a.send(0x11, b"\x02") and a.send(0x10, bytearray(b"\x03"))
    t[0] = 9
    assert b.recv(0.0) == (0x10, b"\x01", 5)
    seen = []
    assert b.drain(lambda *f: seen.append(f), 10) == 1 and seen == [(0x10, b"\x03", 5)]
    assert b.recv(0.0) is None
    a.fail_sends = 1
    assert a.send(0x10, b"") is False and a.tx_errors == 1 and a.send(0x10, b"")


@pytest.mark.parametrize("controller, case", [("arcnn", 4), ("pid", 2)])
def test_both_nodes_on_fake_links_give_the_bus_bits(rig_cfg, controller, case):
    cfg = replace_path(replace_path(rig_cfg, "sim.steady_start_s", 1.0), "sim.duration_s", 2.0)
    with LockstepRig(cfg, controller, case) as bus, LockstepRig(cfg, controller, case, fake_links=True) as fake:
        on_bus = [bus.step() for _ in range(1500)]
        on_fake = [fake.step() for _ in range(1500)]
        assert fake.supervisor.armed and fake.emulator.samples == 1500
    assert on_fake == on_bus
    assert max(abs(u) for u in on_bus) > 0.1  # the loop really moved the valve
