"""`arcnn-hil replay DIR`: a record's sensor frames through the controller node again, offline.

The record's CAN log is a tape of what the controller node's link did, in
order: frames received (the sensor frames, each with its receipt stamp) and
frames sent (SYNC, valve command, status).  :class:`ReplayLink` plays it
back under the very :class:`~runtime.node.controller_node.ControllerNode`
the rig ran: ``recv`` hands out the next frame while the tape's next event
is a receipt and says "nothing more" (``None``: the recorded wait ended
there) as soon as it is a send; ``send`` checks the sent frame against the
tape's.  Each cycle runs at its scheduled instant from the signal log
(``t_ns``), with the loop fault the pacer handed it.  What comes out is
compared with what the rig sent: the command as a float (the signal log's
``command_v``, float64) and the valve frame's bytes.

Supervision.  A lockstep record replays with the simulator's supervisor
(runtime.sim.lockstep.sim_supervisor_config), which sees exactly the inputs
it saw.  A real-time record's supervisor decided on things that do not
replay (wall-clock ages, the pacer's overruns, the bus state), so its
decisions are taken from the record, cycle by cycle (``state``,
``stepped``): the node still gathers, checks, runs the controller and
encodes; arming resets the controller where the rig's did.

Verdicts:

* lockstep: the commands must be equal bit for bit (``==`` on float64) and
  every valve frame byte for byte;
* real time: ``|Δu| <= 1e-9 V + 1e-9·|u|``.  The same code on the same
  inputs is deterministic, so on the recording machine this replays exactly
  too; the tolerance is for a record replayed on another machine, whose
  libm may round ``exp``/``atan``/``sqrt`` differently in the last bit.
  Replay is open loop (the measurements do not depend on the replayed
  command), so such differences only travel through the estimators' stable
  filters and stay near 1e-12 relative; 1 nV is six decades below the valve
  frame's 1 mV step and far below any change that means something.  A
  valve frame may then differ by one LSB where the command sits on a
  rounding boundary; such frames are counted, not failed.

A segment that begins mid-run (cut on time, reason ``interval``) is replayed
from the segment holding the last arming, following the records' links.  So
is one recovered from a killed daemon's staging folder (reason ``recovered``:
why it was cut is lost), or alone when its predecessor is gone and its first
row is unarmed.

Exit code 0 when the replay matches, 4 (EXIT_CHECK) when it diverges, 2
when the record cannot be replayed (no CAN log: a direct-transport run).
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from runtime.app import EXIT_CHECK, EXIT_CONFIG, EXIT_OK
from runtime.control.supervisor import Fault, State, Supervisor
from runtime.frames import layout_for
from runtime.node.control_side import ControlSide
from runtime.node.controller_node import ControllerNode
from runtime.record import jsonsafe
from runtime.sim.record import Record, RecordError, find_records, is_record, why_not_record

RT_ATOL_V = 1e-9
RT_RTOL = 1e-9


class ReplayError(Exception):
    """The record cannot be replayed (said why)."""


# --------------------------------------------------------------------------------------
# Link, waiter, supervisor


class ReplayLink:
    """The link contract (send/recv/drain/clock_ns) over a recorded tape of one node's frames.

    ``tape``: ``(is_rx, can_id, data, t_rx_ns)`` in the order the rig's link
    saw them.  ``rx_stamp``: None to use the tape's stamps, or a callable
    giving the stamp of a receipt now (lockstep: the cycle's instant).
    """

    def __init__(self, tape, valve_id: int, rx_stamp=None):
        self.tape = tape
        self.pos = 0
        self.now_ns = 0
        self.valve_id = valve_id
        self.rx_stamp = rx_stamp
        # The bus as the replayed node sees it: healthy (the rig's bus faults are in the record's
        # supervisor decisions).
        self.bus_off = False
        self.error_passive = False
        self.bus_errors = 0
        self.closed = False
        self.sent = []  # this cycle's sends: (can_id, data, recorded data or None)
        self.misaligned = []  # (tape position, what was sent, what the tape holds)
        self.tx_frames = self.rx_frames = 0

    def clock_ns(self) -> int:
        """The cycle's instant, or the newest receipt this cycle: the rig's clock was at least there."""
        return self.now_ns

    def recv(self, timeout_s: float = 0.0):
        if self.pos < len(self.tape):
            is_rx, can_id, data, t_rx = self.tape[self.pos]
            if is_rx:
                self.pos += 1
                self.rx_frames += 1
                if self.rx_stamp is not None:
                    t_rx = self.rx_stamp()
                elif t_rx > self.now_ns:
                    self.now_ns = t_rx
                return can_id, data, t_rx
        return None

    def drain(self, handler, max_frames: int) -> int:
        n = 0
        while n < max_frames:
            frame = self.recv(0.0)
            if frame is None:
                break
            handler(*frame)
            n += 1
        return n

    def send(self, can_id: int, data: bytes, timeout_s: float | None = None) -> bool:
        self.tx_frames += 1
        if self.pos < len(self.tape):
            is_rx, rid, rdata, _ = self.tape[self.pos]
            if not is_rx and rid == can_id:
                self.pos += 1
                self.sent.append((can_id, data, rdata))
                return True
            # An rx frame here was received by the rig before this send: the
            # replayed node stopped listening earlier than the rig's did.
            self.misaligned.append((self.pos, can_id, (is_rx, rid)))
        else:
            self.misaligned.append((self.pos, can_id, None))
        self.sent.append((can_id, data, None))
        return True

    def close(self) -> None:
        self.closed = True


class ReplayWaiter:
    """The recorded wait: whatever the tape holds before the next send, then nothing."""

    def recv(self, link, deadline_ns: int):
        return link.recv(0.0)


class RecordedSupervisor(Supervisor):
    """The supervisor's decisions as the record holds them (real-time records; see the module doc).

    :meth:`set_row` before each cycle with the row's ``state``, ``fault`` and
    ``stepped``; the controller runs when the rig's did (ARMED after the
    cycle, or it ran and its output tripped a fault), a reset re-arms the
    inputs where the rig's did (FAULT, then not).
    """

    def __init__(self, cfg, period_s: float):
        super().__init__(cfg, period_s)
        self._prev = State.WAIT_SENSORS
        self._row = (State.WAIT_SENSORS, Fault.NONE, False)

    def set_row(self, state: int, fault: int, stepped: bool) -> None:
        self._row = (State(state), Fault(fault), stepped)

    @property
    def reset_pending(self) -> bool:
        return self._prev == State.FAULT and self._row[0] != State.FAULT

    def evaluate(self, sensors, fresh_data, loop_fault=Fault.NONE, bus_fault=Fault.NONE) -> bool:
        state, fault, stepped = self._row
        run = state == State.ARMED or (stepped and state == State.FAULT)
        self.just_armed = run and self._prev != State.ARMED
        self._prev = State.ARMED if run else state
        self.state = State.ARMED if run else state
        self.fault = Fault.NONE if run else fault
        return run

    def check_output(self, command_v: float, tracking_error_m: float) -> bool:
        state, fault, _ = self._row
        if state == State.FAULT and self.state == State.ARMED:
            self.state = self._prev = State.FAULT
            self.fault = fault
            self.faults_latched += 1
            return False
        return True


# --------------------------------------------------------------------------------------
# Loading


def segment_chain(path: Path) -> list[Record]:
    """The record at ``path``, preceded by the segments back to its last arming when it was cut on time.

    A segment recovered from a killed daemon's staging folder (reason
    ``recovered``) lost why it was cut: it is followed back like an
    ``interval`` one while the segment before it is there (a longer history
    replays the same), and replayed alone only if its first row is unarmed
    (then it holds its arming, as an ``arming`` cut's does).
    """
    chain = [_load(path)]
    while (reason := chain[0].meta.get("reason")) in ("interval", "recovered"):
        prev = chain[0].previous()
        if prev is None or not is_record(prev):
            if reason == "recovered" and not _begins_armed(chain[0]):
                break
            cut = "segment cut on time" if reason == "interval" else "recovered after its daemon was killed"
            raise ReplayError(f"{chain[0].path.name} begins mid-run ({cut}) and the segment "
                              f"before it, {prev.name if prev else '?'}, is not there (retention?): the "
                              "controller's state at its start cannot be rebuilt")
        chain.insert(0, _load(prev))
    return chain


def _begins_armed(rec: Record) -> bool:
    try:
        state = rec.column("state")
    except (KeyError, RecordError):
        return True  # cannot tell: the safe answer is "mid-run"
    return len(state) == 0 or int(state[0]) == State.ARMED  # the signal log's ``state`` column holds the State


# Problems of the summary itself: without it replay cannot tell what the record is.
_SUMMARY_UNREADABLE = (": missing", ": not a regular file", ": unreadable", ": not valid JSON", ": a JSON ")


def _load(path: Path) -> Record:
    try:
        rec = Record(path)
    except RecordError as exc:
        raise ReplayError(str(exc)) from exc
    for p in rec.problems:
        if p.startswith(str(rec.path / "summary.json")) and any(m in p for m in _SUMMARY_UNREADABLE):
            raise ReplayError(f"{p}: the summary says what was replayed (controller, lockstep or real "
                              "time, frames not recorded)")
    return rec


def _layout(cfg, rec: Record):
    """The record's own frame layout: its copies of the mapping and the DBC, never the project's."""
    from drivers import LayoutError

    for key in ("frames_path", "dbc_path"):
        name = getattr(cfg.layout, key)
        if not name:
            continue
        p = Path(name) if Path(name).is_absolute() else rec.path / name
        if not p.is_file():
            raise ReplayError(f"{p}: " + ("missing" if not p.exists() else "not a regular file")
                              + f" (layout.{key} of the record's config.yaml: the layout the run used)")
    try:
        return layout_for(cfg)
    except (LayoutError, ValueError) as exc:  # UnicodeDecodeError too: a damaged copy
        msg = " ".join(str(exc).split())  # YAML errors span lines
        if isinstance(exc, UnicodeDecodeError):  # the DBC reader falls back to cp1252: the mapping
            msg = f"{rec.path / cfg.layout.frames_path}: not UTF-8: {msg}"
        elif str(rec.path) not in msg:
            msg = f"{rec.path}: {msg}"
        raise ReplayError(f"{msg} (the record's frame layout)") from exc


def _tape(chain: list[Record]) -> tuple[list, int]:
    tape = []
    dropped = 0
    for rec in chain:
        log = rec.frames()
        if log is None:
            raise ReplayError(f"{rec.path.name}: no CAN log (a direct-transport run has no frames to replay)")
        off = rec.can_epoch_offset_ns or 0
        for f in log.frames:
            # Epoch seconds back to the link's clock; a float epoch keeps about 0.24 µs.
            tape.append((bool(f.is_rx), f.can_id, bytes(f.data), int(round(f.timestamp * 1e6)) * 1000 - off))
        rd = rec.summary.get("recording", {}) or {}
        dropped += int(rd.get("frames_dropped", 0) or 0)
    return tape, dropped


# --------------------------------------------------------------------------------------
# The replay


def replay(path: str | Path, *, controller: str | None = None, overrides: list[str] | None = None,
           atol_v: float | None = None, rtol: float | None = None, keep: int = 10) -> dict:
    """Replay the record at ``path``; returns the verdict as plain data (see the module doc)."""
    chain = segment_chain(Path(path))
    first = chain[0]
    if "plant" in first.role:
        raise ReplayError(f"{first.path}: a plant record (the emulator's side of the bus): replay takes the "
                          "controller node's record, from `run` or `control`")
    cfg = first.config
    if cfg is None:
        raise ReplayError(f"{first.path}/config.yaml: {first.config_error}")
    if overrides:
        # The record's configuration with KEY=VALUE applied, validated as a file would be (--set).
        from runtime.config.tree import load_config

        cfg = load_config(first.path / "config.yaml", sets=overrides)
    name = controller or first.controller
    if not name:
        raise ReplayError(f"{first.path}: the summary names no controller; pass --controller")
    from runtime.control.registry import CONTROLLERS

    if name not in CONTROLLERS:
        raise ReplayError(f"{first.path / 'summary.json'}: controller {name!r} is not one of {list(CONTROLLERS)}; "
                          "pass --controller")
    lockstep = not first.real_time
    exact = lockstep and atol_v is None and rtol is None
    atol = 0.0 if exact else (RT_ATOL_V if atol_v is None else atol_v)
    rtol = 0.0 if exact else (RT_RTOL if rtol is None else rtol)

    cols = ("t_ns", "t", "cycle", "cycles", "state", "fault", "loop_fault", "stepped", "command_v")
    try:
        rows = {c: np.concatenate([r.column(c) for r in chain]) for c in cols}
    except KeyError as exc:
        raise ReplayError(f"{first.path / 'signals.npy.xz'}: {exc.args[0]}") from exc
    n = len(rows["t_ns"])
    if n == 0:
        why = "; ".join(p for r in chain for p in r.problems) or f"{first.path / 'signals.npy.xz'}: no rows"
        raise ReplayError(f"the signal log holds no complete row: {why}")
    try:
        tape, frames_missing = _tape(chain)
    except RecordError as exc:
        raise ReplayError(str(exc)) from exc
    layout = _layout(cfg, first)
    valve = layout["valve"]
    valve_sent = sum(1 for is_rx, cid, _, _ in tape if not is_rx and cid == valve.can_id)
    signal_rows = n
    truncated = valve_sent < n
    if truncated:
        # A record cut short (killed daemon): its CAN log and signal log end at different
        # flushes.  Replay the cycles whose valve frame is on the tape.
        n = valve_sent
        rows = {c: v[:n] for c, v in rows.items()}
        if n == 0:
            why = "; ".join(p for r in chain for p in r.problems)
            raise ReplayError(f"{first.can_log_path or first.path}: the CAN log holds no valve command"
                              + (f" ({why})" if why else ""))

    control = ControlSide(cfg, name)
    if lockstep:
        from runtime.sim.lockstep import sim_supervisor_config

        sup = Supervisor(sim_supervisor_config(cfg), cfg.loop.period_s)
    else:
        sup = RecordedSupervisor(cfg.supervisor, cfg.loop.period_s)
    link = ReplayLink(tape, valve.can_id, rx_stamp=(lambda: link.now_ns) if lockstep else None)
    node = ControllerNode(control, link, layout, cfg.node, cfg.loop.period_s, sup, ReplayWaiter(), e2e=cfg.e2e,
                          safe_command_v=cfg.supervisor.safe_command_v)
    t_ns, t = rows["t_ns"], rows["t"]
    node.start(int(t_ns[0]) - int(rows["cycle"][0]) * first.period_ns)  # t_ns = t0 + cycle·period
    node.cycles = int(rows["cycles"][0]) - 1
    # Alive counters continue from the rig's: the frames' E2E bytes then match too.
    for fname, codec in node.tx.codecs.items():
        if codec.counter_modulo:
            for is_rx, cid, data, _ in tape:
                if not is_rx and cid == codec.can_id:
                    node.tx.counters[fname] = codec.decode_counter(data)
                    break

    recorded_u = rows["command_v"]
    diverged = []
    stepped_diffs = 0
    first_stepped = None
    frame_diffs = 0
    max_du = 0.0
    replayed = np.empty(n)
    for i in range(n):
        k = int(rows["cycle"][i])
        now = int(t_ns[i])
        link.now_ns = now
        link.sent.clear()
        node.loop_fault = Fault(int(rows["loop_fault"][i]))
        if not lockstep:
            sup.set_row(int(rows["state"][i]), int(rows["fault"][i]), bool(rows["stepped"][i]))
        u = node.cycle(k, now)
        replayed[i] = u
        if node.stepped != bool(rows["stepped"][i]):
            stepped_diffs += 1
            if first_stepped is None:
                first_stepped = {"row": i, "cycle": k, "recorded": bool(rows["stepped"][i])}
        r = float(recorded_u[i])
        same = (u == r) or (math.isnan(u) and math.isnan(r))
        du = abs(u - r) if not same else 0.0
        if not same and not (du <= atol + rtol * abs(r)):
            if len(diverged) < keep:
                diverged.append({"row": i, "cycle": k, "t_s": float(t[i]), "recorded_v": r, "replayed_v": u,
                                 "delta_v": u - r, "nonfinite": _nonfinite(recorded_v=r, replayed_v=u,
                                                                           delta_v=u - r)})
            else:
                diverged.append(None)
        if du > max_du or math.isnan(du):
            max_du = du
        for cid, data, rdata in link.sent:
            if cid == valve.can_id and rdata is not None and data != rdata:
                frame_diffs += 1
    n_div = len(diverged)
    diverged = [d for d in diverged if d is not None]
    bad_frames = frame_diffs if exact else 0
    ok = n_div == 0 and not link.misaligned and bad_frames == 0 and stepped_diffs == 0
    result = {
        "record": str(Path(path)),
        "segments": [r.path.name for r in chain],
        "kind": "lockstep" if lockstep else "real-time",
        "controller": name,
        "overrides": list(overrides or []),
        "cycles": n,
        "match": ok,
        "exact": exact,
        "tolerance_v": None if exact else {"atol": atol, "rtol": rtol},
        "divergent_cycles": n_div,
        "first_divergence": diverged[0] if diverged else None,
        "divergences": diverged,
        "max_abs_delta_v": max_du,
        # JSON writes a non-finite number as null: which it was ("nan", "inf", "-inf"), by key.
        "nonfinite": _nonfinite(max_abs_delta_v=max_du),
        "bit_identical_cycles": int(np.sum((replayed == recorded_u) | (np.isnan(replayed) & np.isnan(recorded_u)))),
        "valve_frames_differing": frame_diffs,
        "stepped_differing": stepped_diffs,
        "first_stepped_difference": first_stepped,
        "tape_misaligned": len(link.misaligned),
        "first_misalignment": list(link.misaligned[0][:2]) if link.misaligned else None,
        "frames_not_recorded": frames_missing,
        "tape_frames_left": len(tape) - link.pos,
        "truncated_to_tape": truncated,
        "signal_rows": signal_rows,
        "problems": [p for r in chain for p in r.problems],
    }
    return result


def _nonfinite(**values) -> dict[str, str]:
    """The non-finite ones of ``values`` as text (``"nan"``, ``"inf"``, ``"-inf"``): what their null was."""
    return {k: text for k, v in values.items() if (text := jsonsafe.nonfinite_text(v)) is not None}


def format_result(res: dict) -> list[str]:
    tol = "bit for bit" if res["exact"] else (f"|Δu| <= {res['tolerance_v']['atol']:g} V + "
                                               f"{res['tolerance_v']['rtol']:g}·|u|")
    lines = [f"replay {res['record']} ({res['kind']}, {res['controller']}"
             + (f", {' '.join(res['overrides'])}" if res["overrides"] else "") + f"): {res['cycles']} cycles, "
             f"compared {tol}"]
    if res["match"]:
        lines.append(f"MATCH: {res['bit_identical_cycles']}/{res['cycles']} commands bit-identical, "
                     f"max |Δu| {res['max_abs_delta_v']:.3g} V, valve frames differing {res['valve_frames_differing']}")
    else:
        d = res["first_divergence"]
        if d is not None:
            lines.append(f"DIVERGED at cycle {d['cycle']} (row {d['row']}, t = {d['t_s']:.6f} s): recorded "
                         f"{d['recorded_v']!r} V, replayed {d['replayed_v']!r} V (Δ {d['delta_v']:.3e} V); "
                         f"{res['divergent_cycles']} of {res['cycles']} cycles differ, max |Δu| "
                         f"{res['max_abs_delta_v']:.3g} V")
        if res["valve_frames_differing"] and res["exact"]:
            lines.append(f"{res['valve_frames_differing']} valve frame(s) differ byte for byte")
        if res["stepped_differing"]:
            f = res["first_stepped_difference"]
            lines.append(f"the controller ran where the rig's did not (or the reverse) in {res['stepped_differing']} "
                         f"cycle(s), first at cycle {f['cycle']} (rig: {'ran' if f['recorded'] else 'held'})")
        if res["tape_misaligned"]:
            lines.append(f"the replayed node's frames left the recorded sequence {res['tape_misaligned']} time(s), "
                         f"first at tape position {res['first_misalignment']}")
    if res.get("truncated_to_tape"):
        lines.append(f"note: replayed the first {res['cycles']} of the {res['signal_rows']} recorded cycles: "
                     "the CAN log ends there")
    for p in res.get("problems", []):
        lines.append(f"note: {p}")
    if res["frames_not_recorded"]:
        lines.append(f"note: {res['frames_not_recorded']} frame(s) were not recorded (queue overflow or a torn log)")
    return lines


def cmd_replay(args) -> int:
    path = Path(args.dir)
    if not is_record(path):
        inside = find_records(path) if path.is_dir() else []
        what = (f"a directory of {len(inside)} run records (`sim --out`); replay one of them, e.g. {inside[0]}"
                if inside else None)
        print(f"arcnn-hil replay: {path}: {what}" if what else f"arcnn-hil replay: {why_not_record(path)}",
              file=sys.stderr)
        return EXIT_CONFIG
    overrides = list(args.gain or []) + list(args.set or [])
    try:
        res = replay(path, controller=args.controller, overrides=overrides, atol_v=args.atol_v, rtol=args.rtol)
    except ReplayError as exc:
        print(f"arcnn-hil replay: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    if args.json:
        jsonsafe.dump(res, sys.stdout, indent=2)  # valid JSON: a NaN or inf command is null ("nonfinite" says which)
        sys.stdout.write("\n")
    else:
        print("\n".join(format_result(res)))
    return EXIT_OK if res["match"] else EXIT_CHECK


__all__ = ["ReplayLink", "ReplayWaiter", "RecordedSupervisor", "replay", "cmd_replay",
           "ReplayError"]
