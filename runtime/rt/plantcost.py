"""What one period of the emulated plant costs here, measured at start-up (`run`, `plant`).

``plant.substeps`` (up to 1000 RK4 steps a period) and ``loop.period_s`` are
validated one by one; together they can ask more of the machine than a period
holds.  The loop then overruns every cycle and latches OVERRUN_STREAK with the
valve safe -- safe, but the reason is not obvious from that.  So the daemons
time a few periods of a scratch copy of the plant model before they start, and
warn when it takes more than :data:`BUDGET_SHARE` of the period.
"""
from __future__ import annotations

import statistics
import time

#: The share of a period the plant model may take before the daemons warn (in `run` the
#: controller, both nodes' bus work and the recording share the same thread).
BUDGET_SHARE = 0.5


def plant_period_cost_us(cfg, case: int, periods: int = 15) -> float:
    """Median µs one period of the plant model (``plant.substeps`` RK4 steps) takes on this machine.

    A scratch :class:`plant_emulator.side.PlantSide` under a mid-range command, so
    the emulator's own state is not touched; the first period (cold caches) is dropped.
    """
    from plant_emulator.side import PlantSide

    plant = PlantSide(cfg, case)
    clock = time.perf_counter_ns
    costs = []
    for k in range(periods + 1):
        t0 = clock()
        plant.advance(1.0 if k % 2 else -1.0)
        costs.append(clock() - t0)
    return statistics.median(costs[1:]) / 1000.0


def check_plant_budget(cfg, case: int, log) -> float:
    """Measure the plant's cost a period and log a warning when it leaves too little of the period."""
    cost = plant_period_cost_us(cfg, case)
    period_us = cfg.loop.period_s * 1e6
    if cost > BUDGET_SHARE * period_us:
        log.warning("emulator: one period of the plant model takes %.0f µs on this machine (plant.substeps=%d) "
                    "against a %.0f µs period: the emulated rig cannot keep real time (the loop will overrun); "
                    "lower plant.substeps or raise loop.period_s", cost, cfg.plant.substeps, period_us)
    return cost
