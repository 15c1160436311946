"""The application's frames: their logical names and signals, who sends them, and typed ports.

drivers/ knows CAN, DBCs, codecs and E2E; this module knows this rig: the
logical frames of :data:`LOGICAL_FRAMES` (``configs/frames.yaml`` maps each
to a DBC message), which node receives which, their rates for the bus-load
budget, and the typed ports on top of the codecs:

- :class:`SensorInput` (controller side): position/velocity and pressure
  frames → latest accepted values, their receipt stamps, and per-frame
  E2E checkers.
- :class:`CommandInput` (emulator side): valve command frames.
- :class:`Transmitter`: encodes and sends any logical frame with its own alive
  counter.

Every ``offer``/``send`` is on the loop path: real-time safe, no logging,
no allocation beyond the frame bytes.  Floor 2: imports drivers only.
"""
from __future__ import annotations

import os

from drivers.e2e import OK_SYNC, E2EChecker, E2EConfig, is_accepted  # noqa: F401 - is_accepted re-exported
from drivers.codegen import run_source
from drivers.layout import load_layout

#: The program's frames and their signals, in the order codecs use.
LOGICAL_FRAMES: dict[str, tuple[str, ...]] = {
    "sync": ("sync_counter",),
    "position": ("position_m", "velocity_m_s"),
    "pressure": ("p1_pa", "p2_pa"),
    "valve": ("valve_command_v", "enable"),
    "controller_status": ("state", "fault_code", "cycle_counter", "timing_us", "tracking_error_m"),
    "emulator_status": ("state", "command_age_ms", "cycle_counter"),
}

#: What each node receives (its link's ``rx_ids``).
CONTROLLER_RX = ("position", "pressure")
EMULATOR_RX = ("sync", "valve")


def load_frames(cfg=None, **kwargs):
    """:func:`drivers.layout.load_layout` for this application's frames."""
    return load_layout(cfg, LOGICAL_FRAMES, **kwargs)


def layout_for(cfg):
    """The frame layout of configuration ``cfg``, relative paths resolved beside its file."""
    base = os.path.dirname(cfg.source_path) if cfg.source_path else None
    return load_layout(cfg.layout, LOGICAL_FRAMES, base_dir=base)


def controller_rx_ids(layout) -> frozenset:
    return layout.ids_of(*CONTROLLER_RX)


def emulator_rx_ids(layout) -> frozenset:
    return layout.ids_of(*EMULATOR_RX)


def frame_rates(cfg, layout) -> dict[str, float]:
    """Frames per second on the bus for this configuration (for the bus-load check)."""
    rate = 1.0 / cfg.loop.period_s
    rates = {name: 1.0 / layout[name].period_s for name in ("controller_status", "emulator_status")}
    rates.update({"position": rate, "pressure": rate, "valve": rate})
    if cfg.node.sync_master:
        rates["sync"] = rate
    return rates


FOREIGN = -1  # offer(): the frame is not one this port reads


def _compile(source: str, filename: str, name: str, **env):
    """Compile generated loop-path code (the ports' offers, the senders) and return ``name``."""
    ns = {"int": int, **env}
    run_source(source, filename, ns)
    return ns[name]


class SensorInput:
    """Latest accepted sensor values and their age (controller side).

    ``period_s`` is the rate the sensors answer at (the loop period; default
    the layout's frame periods): it sets staleness and the live/backlog
    judgement of :mod:`drivers.e2e`.  :meth:`live` says whether the latest
    values came in a live stream; :meth:`echoes` counts frames with repeated
    or older counters (a second sender of our IDs).
    """

    def __init__(self, layout, e2e: E2EConfig | None = None, period_s: float | None = None):
        self.pos_codec = layout["position"]
        self.prs_codec = layout["pressure"]
        self.pos_id = self.pos_codec.can_id
        self.prs_id = self.prs_codec.can_id
        self.pos_check = E2EChecker.for_codec(self.pos_codec, e2e, period_s)
        self.prs_check = E2EChecker.for_codec(self.prs_codec, e2e, period_s)
        self.rx_ids = frozenset((self.pos_id, self.prs_id))
        self.reset()
        self.offer = self._compile_offer()

    def _compile_offer(self):
        """:meth:`offer` with the codecs' decode inlined and the IDs and checkers bound: the same
        state changes and result, one Python call fewer a frame (two sensor frames a cycle)."""
        pos, _ = self.pos_codec.decode_parts(["s.position_m", "s.velocity_m_s"], "            ")
        prs, defaults = self.prs_codec.decode_parts(["s.p1_pa", "s.p2_pa"], "            ")
        lines = [f"def offer(can_id, data, t_rx_ns, s=s, pos_check=pos_check, prs_check=prs_check{defaults}):",
                 f"    if can_id == {self.pos_id}:",
                 "        status = pos_check.check(data, t_rx_ns)",
                 f"        if status <= {OK_SYNC}:",
                 *pos,
                 "            s.position_rx_ns = t_rx_ns",
                 "            s.position_seq += 1",
                 "        else:",
                 "            s.rejected += 1",
                 "            s.last_reject_status = status",
                 "        return status",
                 f"    if can_id == {self.prs_id}:",
                 "        status = prs_check.check(data, t_rx_ns)",
                 f"        if status <= {OK_SYNC}:",
                 *prs,
                 "            s.pressure_rx_ns = t_rx_ns",
                 "            s.pressure_seq += 1",
                 "        else:",
                 "            s.rejected += 1",
                 "            s.last_reject_status = status",
                 "        return status",
                 f"    return {FOREIGN}"]
        return _compile("\n".join(lines), "<SensorInput.offer>", "offer",
                        s=self, pos_check=self.pos_check, prs_check=self.prs_check)

    def reset(self) -> None:
        self.position_m = self.velocity_m_s = 0.0
        self.p1_pa = self.p2_pa = 0.0
        self.position_rx_ns = self.pressure_rx_ns = -1
        # Accepted-frame counts: a cycle has new data when they moved.
        self.position_seq = self.pressure_seq = 0
        self.rejected = 0
        self.last_reject_status = 0
        self.pos_check.reset()
        self.prs_check.reset()

    def offer(self, can_id: int, data: bytes, t_rx_ns: int) -> int:
        """Check and take one frame; returns its E2E status or :data:`FOREIGN`."""
        # ``status <= OK_SYNC`` is drivers.e2e.is_accepted, inlined (three calls a cycle).
        if can_id == self.pos_id:
            status = self.pos_check.check(data, t_rx_ns)
            if status <= OK_SYNC:
                self.position_m, self.velocity_m_s = self.pos_codec.decode(data)
                self.position_rx_ns = t_rx_ns
                self.position_seq += 1
            else:
                self.rejected += 1
                self.last_reject_status = status
            return status
        if can_id == self.prs_id:
            status = self.prs_check.check(data, t_rx_ns)
            if status <= OK_SYNC:
                self.p1_pa, self.p2_pa = self.prs_codec.decode(data)
                self.pressure_rx_ns = t_rx_ns
                self.pressure_seq += 1
            else:
                self.rejected += 1
                self.last_reject_status = status
            return status
        return FOREIGN

    def age_ns(self, now_ns: int) -> int:
        """Age of the older of the two measurements (a huge number before the first)."""
        return max(self.pos_check.age_ns(now_ns), self.prs_check.age_ns(now_ns))

    def error_streak(self) -> int:
        a, b = self.pos_check.consecutive_errors, self.prs_check.consecutive_errors
        return a if a >= b else b  # max(), without the builtin call (once a cycle)

    def live(self, now_ns: int) -> bool:
        """Both latest samples are fresh by counter, age and stream timing (not a backlog).

        Real-time safe.
        """
        p, q = self.pos_check, self.prs_check
        if not (p.live and q.live):
            return False
        # E2EChecker.is_fresh(now_ns) of both, inlined (its receipt stamp read without the
        # t_last_ns property; a checker made by for_codec has a timeout).
        tp, tq = p._t_last_ns, q._t_last_ns
        if tp is None or tq is None or p.timeout_ns is None or q.timeout_ns is None:
            return p.is_fresh(now_ns) and q.is_fresh(now_ns)
        return now_ns - tp <= p.timeout_ns and now_ns - tq <= q.timeout_ns

    def echoes(self) -> int:
        """CRC-valid frames rejected with a repeated or older counter, both IDs (monotonic)."""
        return self.pos_check.echoes + self.prs_check.echoes

    def lost_frames(self) -> int:
        return self.pos_check.lost + self.prs_check.lost


class CommandInput:
    """The newest valid valve command (emulator side)."""

    def __init__(self, layout, e2e: E2EConfig | None = None, period_s: float | None = None):
        self.codec = layout["valve"]
        self.can_id = self.codec.can_id
        self.check = E2EChecker.for_codec(self.codec, e2e, period_s)
        self.rx_ids = frozenset((self.can_id,))
        self.reset()
        self.offer = self._compile_offer()

    def _compile_offer(self):
        """:meth:`offer` with the codec's decode inlined and the ID and checker bound (same
        state changes and result, one Python call fewer a frame)."""
        body, defaults = self.codec.decode_parts(["command", "enable"], "        ")
        lines = [f"def offer(can_id, data, t_rx_ns, c=c, check=check{defaults}):",
                 f"    if can_id != {self.can_id}:",
                 f"        return {FOREIGN}",
                 "    status = check.check(data, t_rx_ns)",
                 f"    if status <= {OK_SYNC}:",
                 *body,
                 "        c.command_v = command",
                 "        c.enabled = enable >= 0.5",
                 "        c.rx_ns = t_rx_ns",
                 "        c.seq += 1",
                 "    else:",
                 "        c.rejected += 1",
                 "    return status"]
        return _compile("\n".join(lines), "<CommandInput.offer>", "offer", c=self, check=self.check)

    def reset(self) -> None:
        self.command_v = 0.0
        self.enabled = False
        self.rx_ns = -1
        self.seq = 0
        self.rejected = 0
        self.check.reset()

    def offer(self, can_id: int, data: bytes, t_rx_ns: int) -> int:
        if can_id != self.can_id:
            return FOREIGN
        status = self.check.check(data, t_rx_ns)
        if status <= OK_SYNC:  # drivers.e2e.is_accepted, inlined
            command, enable = self.codec.decode(data)
            self.command_v = command
            self.enabled = enable >= 0.5
            self.rx_ns = t_rx_ns
            self.seq += 1
        else:
            self.rejected += 1
        return status


class Transmitter:
    """Sends logical frames over a link, each with its own alive counter."""

    def __init__(self, link, layout, names):
        self.link = link
        self.codecs = {n: layout[n] for n in names}
        self.counters = {n: 0 for n in names}
        self.failures = 0
        self.fail_streak = 0  # consecutive failed sends, any frame

    def send(self, name: str, values) -> bool:
        codec = self.codecs[name]
        c = self.counters[name]
        self.counters[name] = c + 1
        ok = self.link.send(codec.can_id, codec.encode(values, c))
        if ok:
            self.fail_streak = 0
        else:
            self.failures += 1
            self.fail_streak += 1
        return ok

    def sender(self, name: str):
        """``send(values) -> bool`` for frame ``name``: :meth:`send` with the look-ups done once.

        For the loop path (a cycle sends three or four frames).  Shares the
        alive counter and the failure counts with :meth:`send`.  The codec's
        ``encode`` is inlined (:meth:`drivers.layout.FrameCodec.encode_parts`):
        the same bytes, one Python call fewer a frame.  ``link.send`` is
        looked up on every call (fault drills replace it).
        """
        codec = self.codecs[name]
        body, defaults, ns = codec.encode_parts("data")
        ns.update(_counters=self.counters, _link=self.link, _tx=self)
        lines = [f"def send(values, _counters=_counters, _link=_link, _tx=_tx{defaults}):",
                 f"    counter = _counters[{name!r}]",
                 f"    _counters[{name!r}] = counter + 1",
                 *body,
                 f"    if _link.send({codec.can_id}, data):",
                 "        _tx.fail_streak = 0",
                 "        return True",
                 "    _tx.failures += 1",
                 "    _tx.fail_streak += 1",
                 "    return False"]
        run_source("\n".join(lines), f"<sender {name}>", ns)
        return ns["send"]
