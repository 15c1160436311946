"""One signal-log row per controller-node cycle: the columns of a run record and the row builder.

The columns (docs/records.md), in this order:

- node: ``t_ns`` (the cycle's scheduled instant, int ns of the loop clock:
  CLOCK_MONOTONIC in real time, simulated time in lockstep), ``cycle`` (the
  cycle's number, counting missed deadlines: ``t_ns = t0 + cycle·period``,
  so the controller's time ``t = cycle·period`` is not stored but formed by
  the reader, bit for bit as the node formed it), ``cycles`` (cycles the node ran,
  its status-frame counter), ``state`` and ``fault`` (supervisor, after the
  cycle), ``loop_fault`` (the pacer's fault handed to the cycle), ``fresh``
  (both sensor frames arrived), ``stepped`` (the controller ran);
- the tracking error ``error_m`` (position − reference) and the reference's
  three derivatives (NaN while the controller does not run); the reference
  itself is ``position_m - error_m`` (:data:`DERIVED`);
- what the controller received: ``position_m, velocity_m_s, p1_pa, p2_pa``;
- ``command_v``: the command sent (the safe command when not armed);
- every signal the controller names (``Controller.signal_names``: z1–z3,
  the estimates, the disturbance estimate, ...);
- real-time loops: ``late_us`` (wake − deadline), ``compute_us`` (wake →
  row), ``in_out_us`` (newest sensor frame in → row; NaN without fresh data);
- emulated runs: the plant's truth: ``sensor_error_m`` (measured − true
  position; ``true_position_m`` is derived), ``true_velocity_m_s``,
  ``true_p1_pa``, ``true_p2_pa``, ``valve_input_v`` (after the case's
  disturbance), ``disturbance_true`` (its additive part, V).

Types are chosen for size (runtime.record.signals): float64 where a value carries
more than 24 bits (the position, the command: replay compares it bit for
bit), float32 for the rest (pressures are whole pascals below 2^24: exact in
float32).  Where the low mantissa bits are noise that costs bytes and tells
nothing, the value is rounded to fewer significant bits before it is stored
(:data:`KEEP_BITS`; the rounding error is at most 2^-bits of the value): the
position to 36 bits (1.5e-11: 15 pm at 1 m, far below any position sensor's
step, so ``round(position_m / resolution)`` still gives the sensor's counts)
and the plant's truth to 16 bits (1.5e-5: 0.3 kPa at 21 MPa; 15 pm on a
sensor error of a micrometre, which is then also the precision of the true
tracking error ``error_m - sensor_error_m``).  The command, the tracking error, the measurements
other than the position, the reference's derivatives and every controller
signal are stored as computed (float64 or float32).

Floor 3: no I/O here.  The sink is anything with ``put(row) -> bool``
(:class:`runtime.record.signals.SignalWriter`); :meth:`CycleRecorder.put` is
real-time safe (one tuple per cycle, no blocking).
"""
from __future__ import annotations

import math

NAN = math.nan

NODE_COLUMNS: tuple[tuple[str, str], ...] = (
    ("t_ns", "i8"), ("cycle", "i8"), ("cycles", "i8"),
    ("state", "u1"), ("fault", "u1"), ("loop_fault", "u1"), ("fresh", "u1"), ("stepped", "u1"),
    ("error_m", "f4"), ("reference_velocity_m_s", "f4"), ("reference_acceleration_m_s2", "f4"),
    ("reference_jerk_m_s3", "f4"),
    ("position_m", "f8"), ("velocity_m_s", "f4"), ("p1_pa", "f4"), ("p2_pa", "f4"),
    ("command_v", "f8"),
)
LOOP_COLUMNS: tuple[tuple[str, str], ...] = (("late_us", "f4"), ("compute_us", "f4"), ("in_out_us", "f4"))
TRUTH_COLUMNS: tuple[tuple[str, str], ...] = (
    ("sensor_error_m", "f4"), ("true_velocity_m_s", "f4"), ("true_p1_pa", "f4"), ("true_p2_pa", "f4"),
    ("valve_input_v", "f4"), ("disturbance_true", "f4"),
)
#: Controller signals kept in float64 (the rest are float32: ~7 significant digits).
F8_SIGNALS: frozenset[str] = frozenset()
#: Controller signals not stored because a stored column is the same number: z1 = x1 − x1d
#: (spec §4) is ``error_m``.
SAME_AS = {"z1": "error_m"}
#: Columns the reader forms (``a - b``) instead of storing them: small differences
#: compress far better than the float64 values they are taken from, at no loss
#: that matters (float32 keeps 7 digits of a micrometre-sized difference).
DERIVED = {
    "reference_m": ("position_m", "error_m"),
    "true_position_m": ("position_m", "sensor_error_m"),
    "true_error_m": ("error_m", "sensor_error_m"),
}

#: Significant bits kept of the columns whose low bits are noise (see the module doc);
#: every other column is stored as computed.
POSITION_BITS, TRUTH_BITS = 36, 16
KEEP_BITS = {"position_m": POSITION_BITS, **{n: TRUTH_BITS for n, _ in TRUTH_COLUMNS}}


def significant_bits(columns) -> dict[str, int]:
    """The columns of ``columns`` stored rounded, with their significant bits (a record's
    ``summary.json`` says so: ``record.significant_bits``)."""
    return {c: KEEP_BITS[c] for c in columns if c in KEEP_BITS}


def splitter(bits: int) -> float:
    """Veltkamp's constant 2^(53 - bits) + 1 for :func:`keep_bits`."""
    if not 1 <= bits <= 52:
        raise ValueError(f"keep_bits: bits {bits} not in 1..52")
    return float(2 ** (53 - bits) + 1)


def keep_bits(x: float, c: float) -> float:
    """``x`` rounded to nearest with the significant bits ``c = splitter(bits)`` leaves.

    Veltkamp's split: three float operations, exact IEEE arithmetic, no
    struct round trip.  NaN stays NaN; ±inf and values so large that ``c·x``
    overflows (|x| > 1e290 or so) are returned as they are.
    """
    g = c * x
    r = g + (x - g)
    return r if r == r else x


_C_POSITION = splitter(POSITION_BITS)
_C_TRUTH = splitter(TRUTH_BITS)

UNITS = {
    "t": "s", "t_ns": "ns", "reference_m": "m", "reference_velocity_m_s": "m/s",
    "reference_acceleration_m_s2": "m/s²", "reference_jerk_m_s3": "m/s³", "position_m": "m",
    "velocity_m_s": "m/s", "p1_pa": "Pa", "p2_pa": "Pa", "error_m": "m", "command_v": "V",
    "late_us": "µs", "compute_us": "µs", "in_out_us": "µs", "true_position_m": "m", "true_velocity_m_s": "m/s",
    "true_p1_pa": "Pa", "true_p2_pa": "Pa", "true_error_m": "m", "valve_input_v": "V",
    "disturbance_true": "V", "z1": "m", "z2": "m/s", "z3": "N", "theta1": "N·s/m", "theta2": "N",
    "theta3": "N", "theta4": "m⁵/(N·s)", "integral_v": "V",
}


def record_columns(controller, *, loop: bool = False, truth: bool = False) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``(names, dtypes)`` of the signal log of a node driving ``controller``."""
    cols = list(NODE_COLUMNS)
    cols += [(n, "f8" if n in F8_SIGNALS else "f4") for n in controller.signal_names if n not in SAME_AS]
    if loop:
        cols += LOOP_COLUMNS
    if truth:
        cols += TRUTH_COLUMNS
    names = tuple(c[0] for c in cols)
    if len(set(names)) != len(names):
        raise ValueError(f"controller signal names clash with the record's: {sorted(names)}")
    return names, tuple(c[1] for c in cols)


def emulator_truth(emulator):
    """``truth()`` for :class:`CycleRecorder` from an emulator node sharing the process (duck-typed:
    ``sample_state``, ``plant.axis.last_valve_input``, ``plant.case_fn``)."""
    plant = emulator.plant
    axis = plant.axis
    case_fn = plant.case_fn

    def truth():
        y, v, p1, p2 = emulator.sample_state
        return y, v, p1, p2, axis.last_valve_input, case_fn(0.0, y, v)

    return truth


class CycleRecorder:
    """Builds the row of each cycle of ``node`` and puts it into ``sink``.

    ``truth()``: the plant's true ``(y, ẏ, P1, P2, valve input, disturbance)``
    at this cycle's sample (emulated runs), or None.
    """

    def __init__(self, node, sink=None, *, loop: bool = True, truth=None):
        self.node = node
        self.sink = sink
        self.loop = loop
        self.truth = truth
        self.controller = node.control.controller
        self.reference = getattr(self.controller, "reference", None)
        self.columns, self.dtypes = record_columns(self.controller, loop=loop, truth=truth is not None)
        names = tuple(self.controller.signal_names)
        # signal_values() minus the ones stored under another name (SAME_AS): a slice when leading.
        skip = [i for i, n in enumerate(names) if n in SAME_AS]
        if skip and skip != list(range(len(skip))):
            raise ValueError(f"{names}: signals stored elsewhere ({sorted(SAME_AS)}) must come first")
        self._skip = len(skip)
        self.rows = 0
        self.dropped = 0

    def row(self, k: int, t_ns: int, fresh: bool, loop_fault: int = 0, late_ns: int = 0, compute_ns: int = 0,
            in_out_ns: int = -1) -> tuple:
        node = self.node
        s = node.sensors
        sup = node.supervisor
        c = self.controller
        t = (t_ns - node.t0_ns) * 1e-9
        stepped = node.stepped
        y = s.position_m
        if stepped:
            e = y - c.reference_position
            r = self.reference
            if r is not None:
                _, rv, ra, rj = r.trajectory.eval(t - r.origin_s)
            else:
                rv = ra = rj = NAN
        else:
            e = rv = ra = rj = NAN
        sv = c.signal_values()
        if self._skip:
            sv = sv[self._skip:]
        row = (t_ns, k, node.cycles, int(sup.state), int(sup.fault), int(loop_fault), 1 if fresh else 0,
               1 if stepped else 0, e, rv, ra, rj, keep_bits(y, _C_POSITION), s.velocity_m_s, s.p1_pa, s.p2_pa,
               node.command_v, *sv)
        if self.loop:
            row += (late_ns * 1e-3, compute_ns * 1e-3, in_out_ns * 1e-3 if in_out_ns >= 0 else NAN)
        truth = self.truth
        if truth is not None:
            ty, tv, tp1, tp2, valve, dist = truth()
            c16 = _C_TRUTH
            row += (keep_bits(y - ty, c16), keep_bits(tv, c16), keep_bits(tp1, c16),
                    keep_bits(tp2, c16), keep_bits(valve, c16), keep_bits(dist, c16))
        return row

    def put(self, k: int, t_ns: int, fresh: bool, loop_fault: int = 0, late_ns: int = 0, compute_ns: int = 0,
            in_out_ns: int = -1) -> bool:
        """The row of the cycle just run, into the sink. Real-time safe (never blocks)."""
        sink = self.sink
        if sink is None:
            return False
        ok = sink.put(self.row(k, t_ns, fresh, loop_fault, late_ns, compute_ns, in_out_ns))
        if ok:
            self.rows += 1
        else:
            self.dropped += 1
        return ok
