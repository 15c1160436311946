"""`arcnn-hil sweep SPEC.yaml`: many closed-loop runs over configuration values.

A sweep is a set of *samples* (values for some configuration keys, by dotted
path: ``plant.mass_kg``, ``controllers.arcnn.k1``) times the controllers times
the disturbance cases.  Samples come from a grid (every combination), from a
Monte-Carlo draw (uniform, normal, log-uniform, choice; a seed), or both (each
grid point with every draw).  The same samples are used for every controller
and case (common random numbers: controllers are compared on the same plants).

The spec (YAML, read by the hardened reader like a configuration)::

    config: ../configs/emulated-rig.yaml   # optional, relative to the spec; --config wins
    controllers: [arcnn, arc]              # or all (default)
    cases: [1, 4]                          # or all (default)
    transport: direct                      # or bus; default: the config's sim.transport
    fixed:                                 # set on every run
      sim.duration_s: 5.0
      sim.steady_start_s: 2.5
    metric: steady_max_error_m             # judged and ranked (default)
    bound: 1.0e-4                          # pass: not diverged and metric <= bound
    grid:                                  # every combination, last key fastest
      controllers.arcnn.k1: [200.0, 250.0, 300.0]
    monte_carlo:
      samples: 200
      seed: 1
      parameters:
        plant.mass_kg: {distribution: uniform, low: 30.0, high: 50.0}
        plant.bulk_modulus_pa: {distribution: log-uniform, low: 1.0e8, high: 4.0e8}
        plant.coulomb_friction_n: {distribution: normal, mean: 10.0, std: 2.0, min: 0.0}
        plant.spool_order: {distribution: choice, values: [none, first]}

A parameter whose configuration field is an integer gets its (uniform, normal,
log-uniform) draw rounded; grid and choice values go to the schema as given.
``seed`` is 0 when left out.  At most :data:`MAX_RUNS` runs in one sweep.
Every run's configuration is built like a file's (onto the configuration
file's mapping: the spec's ``fixed``, then ``--set``, then the sample) and
validated before anything runs: a bad key path or value exits 2 naming it.
So is what ``sim`` checks (the frame layout; the bus load over the bus, exit
3), and every value of a ``choice``, drawn by the seed or not.

Engines: a local process pool (default; ``--jobs``), or an existing Dask
distributed cluster (``--dask ADDRESS``; ``pip install 'arcnn-hil[dask]'``,
workers with this package installed, one thread each since a run holds the
GIL).  The samples are drawn in this process, every run is a pure function of
its configuration, and results are put back in run order: the records are
identical whichever engine ran them (tests/test_sweep.py).  Only the timing
section of the summary differs.

With ``--out DIR`` this process keeps a journal of the runs done,
``DIR/runs.partial.jsonl`` (:class:`Journal`); after Ctrl-C or a lost worker,
``--resume`` runs only the others and writes what an uninterrupted sweep
writes (docs/sweep.md, "Resuming"; tests/test_sweep_resume.py).
"""
from __future__ import annotations

import csv
import io
import itertools
import json
import math
import os
import random
import sys
import time
from dataclasses import dataclass, fields, is_dataclass
from pathlib import Path
from typing import Any

from runtime.app import EXIT_CONFIG, EXIT_FAULT, EXIT_OK
from runtime.config.schema import build
from runtime.config.tree import DEFAULT_CONFIG, Config, validate_whole
from runtime.config.yamlsafe import (ConfigFileError, NotASection, apply_sets, excerpt, parse_set, read_config_mapping,
                                     set_in)
from runtime.control.registry import CONTROLLERS
from runtime.errors import ConfigError
from runtime.record import jsonsafe

CASES = (1, 2, 3, 4)
DISTRIBUTIONS = ("uniform", "normal", "log-uniform", "choice")
_DISTRIBUTION_ALIASES = {"log_uniform": "log-uniform", "loguniform": "log-uniform"}
# Per-run metrics a spec may judge by (numbers in every run's metrics).
METRICS = ("steady_max_error_m", "rms_error_m", "max_abs_command_v", "ratio_to_paper",
           "valve_saturated_fraction")
SPEC_KEYS = ("config", "controllers", "cases", "transport", "fixed", "metric", "bound", "grid", "monte_carlo")
# At most this many runs in one sweep (samples x controllers x cases), refused before anything is
# drawn: a typo of a few zeros in `samples:` or a grid of many axes must not hang the planning.
MAX_RUNS = 100_000
#: runtime.sim.sweep.json_safe, as before the one of runtime.record.jsonsafe replaced it (a name, not an
#: import that nothing here uses).
json_safe = jsonsafe.json_safe


# --------------------------------------------------------------------------------------
# The spec


@dataclass(frozen=True)
class Distribution:
    key: str
    kind: str
    args: tuple  # uniform/log-uniform: (low, high); normal: (mean, std, min, max); choice: values


@dataclass(frozen=True)
class SweepSpec:
    source: str
    config: str | None
    controllers: tuple[str, ...]
    cases: tuple[int, ...]
    transport: str | None
    fixed: tuple[tuple[str, Any], ...]
    metric: str
    bound: float | None
    grid: tuple[tuple[str, tuple], ...]
    samples: int
    seed: int
    distributions: tuple[Distribution, ...]

    @property
    def parameters(self) -> tuple[str, ...]:
        """The swept keys, grid first, in the order the spec gives them."""
        return tuple(k for k, _ in self.grid) + tuple(d.key for d in self.distributions)

    def as_dict(self) -> dict:
        return {
            "source": self.source, "config": self.config, "controllers": list(self.controllers),
            "cases": list(self.cases), "transport": self.transport, "fixed": dict(self.fixed),
            "metric": self.metric, "bound": self.bound, "grid": {k: list(v) for k, v in self.grid},
            "monte_carlo": {"samples": self.samples, "seed": self.seed,
                            "parameters": {d.key: _distribution_dict(d) for d in self.distributions}}
            if self.distributions else None,
        }


def _distribution_dict(d: Distribution) -> dict:
    if d.kind == "choice":
        return {"distribution": "choice", "values": list(d.args)}
    if d.kind == "normal":
        mean, std, lo, hi = d.args
        out = {"distribution": "normal", "mean": mean, "std": std}
        if lo is not None:
            out["min"] = lo
        if hi is not None:
            out["max"] = hi
        return out
    return {"distribution": d.kind, "low": d.args[0], "high": d.args[1]}


def run_count(spec: SweepSpec) -> int:
    """The number of runs of ``spec`` (grid points x samples x controllers x cases), without planning them."""
    return math.prod(len(v) for _, v in spec.grid) * spec.samples * len(spec.controllers) * len(spec.cases)


def _err(source: str, key: str, message: str):
    raise ConfigFileError(source, key, message)


def _number(source: str, key: str, value, *, positive=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        _err(source, key, f"expected a number, got {value!r}")
    try:
        x = float(value)
    except ValueError:
        _err(source, key, f"expected a number, got {value!r}")
    if not math.isfinite(x):
        _err(source, key, f"{value!r} is not finite")
    if positive and x <= 0.0:
        _err(source, key, f"{value!r} must be > 0")
    return x


def _int(source: str, key: str, value, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        _err(source, key, f"expected an integer >= {lo}, got {value!r}")
    return value


def _dotted(source: str, key: str, name) -> str:
    if not isinstance(name, str) or not name or any(not p.isidentifier() for p in name.split(".")):
        _err(source, key, f"{name!r} is not a dotted configuration key (e.g. plant.mass_kg)")
    return name


def _list_of(source: str, key: str, value, allowed: tuple, kind=str) -> tuple:
    if value is None or value == "all":
        return tuple(allowed)
    items = [value] if isinstance(value, (str, int)) and not isinstance(value, bool) else value
    if not isinstance(items, list) or not items:
        _err(source, key, f"expected 'all' or a non-empty list of {list(allowed)}")
    out = []
    for i, item in enumerate(items):
        if isinstance(item, bool) or not isinstance(item, kind) or item not in allowed:
            _err(source, f"{key}[{i}]", f"{item!r} is not one of {list(allowed)}")
        if item in out:
            _err(source, f"{key}[{i}]", f"{item!r} is listed twice")
        out.append(item)
    return tuple(out)


def _parse_distribution(source: str, key: str, name: str, d) -> Distribution:
    path = f"monte_carlo.parameters.{name}"
    if not isinstance(d, dict):
        _err(source, path, "expected a mapping with 'distribution' and its arguments")
    kind = d.get("distribution")
    if isinstance(kind, str):  # a list or a mapping here is not a name (and not hashable)
        kind = _DISTRIBUTION_ALIASES.get(kind, kind)
    if kind not in DISTRIBUTIONS:
        _err(source, f"{path}.distribution", f"{excerpt(d.get('distribution'))} is not one of {list(DISTRIBUTIONS)}")
    expected = {"uniform": ("low", "high"), "log-uniform": ("low", "high"),
                "normal": ("mean", "std", "min", "max"), "choice": ("values",)}[kind]
    for k in d:
        if k != "distribution" and k not in expected:
            _err(source, f"{path}.{k}", f"not an argument of {kind}; expected {list(expected)}")
    if kind == "choice":
        values = d.get("values")
        if not isinstance(values, list) or not values:
            _err(source, f"{path}.values", "expected a non-empty list")
        return Distribution(name, kind, tuple(values))
    if kind == "normal":
        for k in ("mean", "std"):
            if k not in d:
                _err(source, f"{path}.{k}", "is required")
        mean = _number(source, f"{path}.mean", d["mean"])
        std = _number(source, f"{path}.std", d["std"], positive=True)  # std 0: a constant, which goes in fixed:
        lo = _number(source, f"{path}.min", d["min"]) if "min" in d else None
        hi = _number(source, f"{path}.max", d["max"]) if "max" in d else None
        if lo is not None and hi is not None and not lo < hi:
            _err(source, f"{path}.max", f"must be above min = {lo}")
        return Distribution(name, kind, (mean, std, lo, hi))
    for k in ("low", "high"):
        if k not in d:
            _err(source, f"{path}.{k}", "is required")
    lo = _number(source, f"{path}.low", d["low"], positive=kind == "log-uniform")
    hi = _number(source, f"{path}.high", d["high"], positive=kind == "log-uniform")
    if not lo < hi:
        _err(source, f"{path}.high", f"must be above low = {lo} (a constant value goes in fixed:)")
    if not math.isfinite(hi - lo):  # rng.uniform draws low + (high - low) * u: inf, not a number
        _err(source, f"{path}.high", f"the range [{lo:g}, {hi:g}] is wider than a float; allowed high - low "
                                     f"at most {sys.float_info.max:g}")
    return Distribution(name, kind, (lo, hi))


def parse_spec(data: Any, source: str) -> SweepSpec:
    """A validated :class:`SweepSpec` from the spec's mapping; errors name the spec file and key."""
    if not isinstance(data, dict):
        _err(source, "", "a sweep spec is a mapping (see `arcnn-hil sweep --help`)")
    for key in data:
        if key not in SPEC_KEYS:
            import difflib

            close = difflib.get_close_matches(str(key), SPEC_KEYS, n=1)
            _err(source, str(key), "unknown key" + (f"; did you mean {close[0]!r}?" if close
                                                    else f"; known keys: {list(SPEC_KEYS)}"))
    config = data.get("config")
    if config is not None and not isinstance(config, str):
        _err(source, "config", f"expected a path, got {config!r}")
    controllers = _list_of(source, "controllers", data.get("controllers"), tuple(CONTROLLERS))
    cases = _list_of(source, "cases", data.get("cases"), CASES, int)
    transport = data.get("transport")
    if transport not in (None, "bus", "direct"):
        _err(source, "transport", f"{transport!r} is not one of ['bus', 'direct']")
    fixed = data.get("fixed") or {}
    if not isinstance(fixed, dict):
        _err(source, "fixed", "expected a mapping of dotted keys to values")
    fixed_items = tuple((_dotted(source, "fixed", k), v) for k, v in fixed.items())
    metric = data.get("metric", "steady_max_error_m")
    if metric not in METRICS:
        _err(source, "metric", f"{metric!r} is not one of {list(METRICS)}")
    if metric == "ratio_to_paper":
        from runtime.sim.metrics import PAPER_STEADY_MAX_ERROR_M

        # Without the paper's figure a run has no ratio: it would be judged failed (and the
        # worst) however well it did.
        missing = [f"{c} case {k}" for k in cases for c in controllers if not PAPER_STEADY_MAX_ERROR_M.get((c, k))]
        if missing:
            _err(source, "metric", f"the paper gives no figure for {', '.join(missing)}: leave those out of "
                                   "controllers/cases, or judge by steady_max_error_m")
    bound = data.get("bound")
    if bound is not None:
        bound = _number(source, "bound", bound)
    grid_data = data.get("grid") or {}
    if not isinstance(grid_data, dict):
        _err(source, "grid", "expected a mapping of dotted keys to lists of values")
    grid = []
    for name, values in grid_data.items():
        _dotted(source, "grid", name)
        if not isinstance(values, list) or not values:
            _err(source, f"grid.{name}", "expected a non-empty list of values")
        grid.append((name, tuple(values)))
    samples, seed, dists = 1, 0, []
    mc = data.get("monte_carlo")
    if mc is not None:
        if not isinstance(mc, dict):
            _err(source, "monte_carlo", "expected a mapping with samples, seed and parameters")
        for k in mc:
            if k not in ("samples", "seed", "parameters"):
                _err(source, f"monte_carlo.{k}", "unknown key; expected samples, seed, parameters")
        samples = _int(source, "monte_carlo.samples", mc.get("samples"), 1)
        seed = _int(source, "monte_carlo.seed", mc.get("seed", 0), 0)
        params = mc.get("parameters")
        if not isinstance(params, dict) or not params:
            _err(source, "monte_carlo.parameters", "expected a mapping of dotted keys to distributions")
        for name, d in params.items():
            _dotted(source, "monte_carlo.parameters", name)
            dists.append(_parse_distribution(source, "monte_carlo.parameters", name, d))
    spec = SweepSpec(source, config, controllers, cases, transport, fixed_items, metric, bound,
                     tuple(grid), samples, seed, tuple(dists))
    runs = run_count(spec)
    if runs > MAX_RUNS:
        _err(source, "monte_carlo.samples" if mc is not None else "grid",
             f"{runs} runs (grid points x samples x controllers x cases); allowed at most {MAX_RUNS}")
    keys = list(spec.parameters)
    fixed_map = dict(fixed_items)
    if transport is not None and "sim.transport" in keys:
        # The spec's transport is every run's: the records would say bus for a run over no bus.
        _err(source, "transport", "is given and sim.transport is also swept; leave one of them out")
    fixed_transport = fixed_map.get("sim.transport", transport)
    if transport is not None and fixed_transport != transport:
        _err(source, "fixed.sim.transport", f"{excerpt(fixed_transport)} contradicts transport: {transport}; "
                                             "leave one of them out")
    for k in keys:
        if keys.count(k) > 1:
            _err(source, k, "swept twice (grid and monte_carlo)")
        if k in fixed_map:
            _err(source, f"fixed.{k}", "is also swept")
    return spec


def read_spec(path: str | Path) -> SweepSpec:
    return parse_spec(read_config_mapping(path), str(path))


# --------------------------------------------------------------------------------------
# Samples and the runs' configurations


def draw(spec: SweepSpec) -> list[dict]:
    """Monte-Carlo draws in a fixed order (sample by sample, parameter by parameter) from ``spec.seed``."""
    if not spec.distributions:
        return [{}]
    rng = random.Random(spec.seed)
    out = []
    for _ in range(spec.samples):
        values = {}
        for d in spec.distributions:
            if d.kind == "uniform":
                x = rng.uniform(*d.args)
            elif d.kind == "log-uniform":
                x = math.exp(rng.uniform(math.log(d.args[0]), math.log(d.args[1])))
            elif d.kind == "normal":
                mean, std, lo, hi = d.args
                x = rng.normalvariate(mean, std)
                # Clipped, not redrawn: the draw sequence stays one number per parameter.
                if lo is not None and x < lo:
                    x = lo
                if hi is not None and x > hi:
                    x = hi
            else:
                x = d.args[rng.randrange(len(d.args))]
            values[d.key] = x
        out.append(values)
    return out


def samples_of(spec: SweepSpec) -> list[dict]:
    """Every sample: each grid point (last key fastest) with every Monte-Carlo draw."""
    points = [dict(zip([k for k, _ in spec.grid], combo))
              for combo in itertools.product(*[v for _, v in spec.grid])]
    return [{**g, **m} for g in points for m in draw(spec)]


def set_path(data: dict, key: str, value) -> dict:
    """``data`` with the dotted ``key`` set (new dicts along the path; refuses to set inside a value)."""
    parts = key.split(".")
    try:
        return set_in(data, parts, value)
    except NotASection as exc:
        raise ConfigError(key, f"cannot set inside {parts[exc.depth]!r}: it is a value, not a section") from None


def _unwrap(tp):
    """``X`` of ``X | None`` (an optional section or value); other types as they are."""
    import types
    import typing

    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return args[0] if len(args) == 1 else tp
    return tp


def field_type(key: str):
    """The declared type of the configuration value at dotted ``key``, from the schema's types alone.

    Not from a built configuration: the configuration without the swept values
    may be invalid (``fixed: {sim.duration_s: 1}`` with the file's
    ``steady_start_s: 10`` while every sample sweeps ``sim.steady_start_s``), and
    an optional section (``controllers.arc``) may be absent.  Raises
    :class:`ConfigError` for an unknown key (the schema's did-you-mean), a path
    that goes on inside a value, and a section.
    """
    import typing

    if key == "source_path":  # not a value of a file: the loader sets it (relative paths resolve beside it)
        raise ConfigError(key, "is the configuration file's path, set by the loader; choose the file with "
                               "config: or --config")
    tp = Config
    parts = key.split(".")
    for i, part in enumerate(parts):
        if not is_dataclass(tp):
            raise ConfigError(key, f"cannot set inside {parts[i - 1]!r}: it is a value, not a section")
        if part not in {f.name for f in fields(tp) if f.init}:
            # The defaults elsewhere are valid: the schema stops at this key, with its hint.
            build(Config, set_path({}, ".".join(parts[: i + 1]), None))
            raise ConfigError(key, "is not a configuration value")
        tp = _unwrap(typing.get_type_hints(tp)[part])
    if is_dataclass(tp):
        raise ConfigError(key, "is a section; sweep one of its values (e.g. plant.mass_kg)")
    return tp


def _current(cfg, key: str):
    """The value at dotted ``key`` of a built configuration."""
    obj = cfg
    for part in key.split("."):
        obj = getattr(obj, part)
    return obj


def _as_recorded(value):
    """A configuration value as a record holds it (tuples as lists, like JSON)."""
    if isinstance(value, tuple):
        return [_as_recorded(v) for v in value]
    return value


def config_path_of(spec: SweepSpec, config_path: str | Path | None = None) -> Path:
    """The configuration file the runs start from: ``--config``, else the spec's ``config:``, else the default."""
    if config_path is None and spec.config is not None:
        config_path = Path(spec.source).resolve().parent / spec.config
    return Path(config_path) if config_path is not None else DEFAULT_CONFIG


@dataclass(frozen=True)
class Job:
    index: int
    sample: int
    controller: str
    case: int
    transport: str
    cfg: Any


#: From this many samples on, the validation before the runs has its own progress bar (about 1 ms a sample).
PLAN_PROGRESS_SAMPLES = 1000


def plan(spec: SweepSpec, config_path: str | Path | None = None, sets=(),
         progress: bool = False) -> tuple[list[dict], list[Job]]:
    """The samples and every run's validated configuration, in run order (sample, case, controller).

    Raises :class:`ConfigError` naming the key path (and the sample) when a
    run's configuration is invalid: nothing has run yet.  Each sample holds
    the values as the runs use them (validated and converted: ``1.0e10``,
    which YAML reads as a string, is the number; a drawn integer is rounded).
    Each configuration also passes runtime.app.check_layout_and_bus, as
    ``sim``'s do (a bus load over the limit keeps its exit code 3), and every
    choice value the seed did not draw is built into the first sample's.
    ``progress`` shows a bar of the validation from
    :data:`PLAN_PROGRESS_SAMPLES` samples on.
    """
    path = config_path_of(spec, config_path)
    base = read_config_mapping(path)
    for key, value in spec.fixed:
        base = set_path(base, key, value)
    base = apply_sets(base, sets)  # the command line has the last word, but for the swept keys
    base["source_path"] = str(path)
    section = {k: "grid" for k, _ in spec.grid} | {d.key: "monte_carlo.parameters" for d in spec.distributions}
    declared = {}
    for key in spec.parameters:
        try:
            declared[key] = field_type(key)
        except ConfigError as exc:
            raise ConfigFileError(f"{spec.source}: {section[key]}", exc.key_path, exc.message) from None
    samples = samples_of(spec)
    # The choice values drawn (the spec's own objects, before the samples hold them converted): those are
    # validated with their samples, the others after them.
    drawn = {(d.key, id(sample[d.key])) for sample in samples for d in spec.distributions if d.kind == "choice"}
    bar = Progress(len(samples), progress and len(samples) >= PLAN_PROGRESS_SAMPLES,
                   label="configurations checked")
    try:
        return _plan(spec, base, declared, samples, bar, drawn)
    finally:
        bar.close()


def _plan(spec: SweepSpec, base: dict, declared: dict, samples: list[dict], bar,
          drawn: set) -> tuple[list[dict], list[Job]]:
    # A draw of a number for an integer field is rounded (a uniform draw of substeps, say); grid
    # and choice values are given, not drawn, and go to the schema as they are.
    rounded = {d.key for d in spec.distributions if d.kind != "choice" and declared[d.key] is int}
    jobs = []
    checked: set = set()  # the inputs of check_layout_and_bus checked already
    first_data = None
    for i, sample in enumerate(samples):
        bar.update(i)
        data = base
        for key, value in sample.items():
            if key in rounded:
                if not math.isfinite(value):  # a normal draw of a huge std, say: no integer is that
                    raise ConfigFileError(_sample_where(spec, i, sample), key, f"the draw {value!r} is not "
                                          "finite; allowed a finite number (narrow the distribution)")
                value = sample[key] = int(round(value))
            data = set_path(data, key, value)
        try:
            cfg = _built(data)
        except ConfigError as exc:
            if not sample or exc.key_path not in sample:
                try:
                    _built(base)
                except ConfigError as base_error:
                    # The file, fixed or --set alone is wrong: said without a sample.  Not another error
                    # of the base, though: a --set of a swept key, which the sample overrides, say.
                    if base_error.key_path == exc.key_path:
                        raise base_error from None
            raise ConfigFileError(_sample_where(spec, i, sample), exc.key_path, exc.message) from None
        if first_data is None:
            first_data = data
        for key in sample:
            sample[key] = _as_recorded(_current(cfg, key))
        transport = spec.transport or cfg.sim.transport
        try:
            if transport == "bus" and cfg.loop.command_delay_cycles < 1:
                raise ConfigError("loop.command_delay_cycles", "is 0: no bus can close a loop without delay; "
                                  "use transport: direct")
            _check_layout_and_bus(cfg, transport, checked)
        except ConfigError as exc:
            error = ConfigFileError(_sample_where(spec, i, sample), exc.key_path, exc.message)
            error.exit_code = getattr(exc, "exit_code", EXIT_CONFIG)  # a bus load over the limit: 3, as for sim
            raise error from None
        for case in spec.cases:
            for name in spec.controllers:
                jobs.append(Job(len(jobs), i, name, case, transport, cfg))
    bar.update(len(samples))
    _check_every_choice(spec, first_data, drawn)
    return samples, jobs


def _built(data: dict) -> Config:
    """A run's configuration from its mapping, validated as :func:`runtime.config.tree.load_config`
    validates a file's (the schema, then what the whole must say: valve limits, reference bounds)."""
    return validate_whole(build(Config, data))


def _check_every_choice(spec: SweepSpec, data: dict, drawn: set) -> None:
    """Every value of a ``choice`` the seed did not draw, in the first sample's configuration.

    A value the schema refuses (``2.0`` for an integer, a name out of its list) is then refused whatever
    the seed, not only by the seeds that happen to draw it.  Each distinct value once.
    """
    for d in spec.distributions:
        if d.kind != "choice":
            continue
        seen = set()
        for j, value in enumerate(d.args):
            same = (type(value), repr(value))
            if (d.key, id(value)) in drawn or same in seen:
                continue
            seen.add(same)
            try:
                _built(set_path(data, d.key, value))
            except ConfigError as exc:
                raise ConfigFileError(f"{spec.source}: monte_carlo.parameters.{d.key}.values[{j}] "
                                      f"{excerpt(value)}", exc.key_path,
                                      f"{exc.message} (every value of a choice is checked, drawn or not)") from None


def _sample_where(spec: SweepSpec, i: int, sample: dict) -> str:
    """Where an error of sample ``i`` is: the spec, the sample's number and its values as they are now."""
    return f"{spec.source}: sample {i} " + excerpt_sample(sample)


def excerpt_sample(sample: dict, limit: int = 200) -> str:
    """A sample as an error message names it: JSON, cut to ``limit`` characters (a drawn integer may be huge)."""
    try:
        text = json.dumps(sample, default=str)
    except ValueError:  # an int beyond Python's digit limit
        text = json.dumps({k: excerpt(v) for k, v in sample.items()})
    return _cut(text, limit)


def _cut(text: str, limit: int) -> str:
    """``text`` cut to ``limit`` characters, an ellipsis last when it was longer."""
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _check_layout_and_bus(cfg, transport: str, checked: set) -> None:
    """What `sim` checks before its runs (runtime.app.check_layout_and_bus): the frame layout, and the bus
    load when the runs use a bus.  Once for each distinct input of that check, not once a sample."""
    import argparse

    from runtime.app import check_layout_and_bus

    # The inputs of check_layout_and_bus: the layout (resolved beside source_path), the bus, and the rates.
    # By repr: the sections hold dicts (can_ids), which do not hash.
    key = repr((cfg.layout, cfg.source_path, cfg.bus, cfg.loop.period_s, cfg.node.sync_master, transport))
    if key not in checked:
        check_layout_and_bus(cfg, argparse.Namespace(command="sim", direct=transport == "direct",
                                                     bus=transport == "bus"))
        checked.add(key)


# --------------------------------------------------------------------------------------
# Running


class EngineError(Exception):
    """The engine cannot run the sweep (no Dask scheduler there, a worker process died): one line."""

    def __init__(self, message: str, exit_code: int = EXIT_CONFIG):
        super().__init__(message)
        self.exit_code = exit_code


def run_job(job: Job) -> tuple[int, dict, float]:
    """One run (in a worker): ``(index, metrics without wall time, wall time s)``.

    A run that raises (a defect that only some configurations reach; a plant
    driven to NaN ends as diverged, without raising) is one failed run, not a
    failed sweep: its metrics are
    ``diverged``/``runaway`` true and ``error``, the exception in one line.
    """
    from runtime.sim.runs import simulate

    t0 = time.perf_counter()
    try:
        metrics = dict(simulate(job.cfg, job.controller, job.case, transport=job.transport).metrics)
        metrics.pop("wall_time_s", None)
        metrics["error"] = None
    except Exception as exc:  # noqa: BLE001 - recorded with the run, the other runs go on
        metrics = {"transport": job.transport, "diverged": True, "runaway": True,
                   "error": " ".join(f"{type(exc).__name__}: {exc}".split())[:240]}
    return job.index, metrics, time.perf_counter() - t0


class Progress:
    """A one-line progress bar on stderr (redrawn at most 10 times a second)."""

    def __init__(self, total: int, enabled: bool, stream=None, label: str = "runs"):
        self.total, self.enabled, self.label = total, enabled, label
        self.stream = stream or sys.stderr
        self.t0 = time.monotonic()
        self.last = 0.0
        self.done = 0

    def update(self, done: int) -> None:
        self.done = done
        if not self.enabled:
            return
        now = time.monotonic()
        if done < self.total and now - self.last < 0.1:
            return
        self.last = now
        elapsed = now - self.t0
        width = 30
        filled = int(width * done / self.total) if self.total else width
        eta = elapsed / done * (self.total - done) if done else 0.0
        self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{self.total} {self.label} "
                          f"{elapsed:6.1f} s, eta {eta:5.1f} s ")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def _in_job_order(outcomes, n_jobs: int, progress: Progress, results: list | None = None,
                  on_result=None) -> list:
    """``run_job``'s ``(index, metrics, wall)`` outcomes, taken as they finish, placed in job order.

    ``n_jobs`` sizes a fresh list; ``results`` (a slot for every run of the sweep, when ``outcomes``
    are only the runs not done yet) may hold the outcomes of a resumed sweep's earlier runs already;
    ``on_result`` is called with each new outcome as it arrives, in this process (the journal).
    """
    if results is None:
        results = [None] * n_jobs
    done = sum(r is not None for r in results)
    for n, outcome in enumerate(outcomes, done + 1):
        results[outcome[0]] = outcome
        if on_result is not None:
            on_result(outcome)
        progress.update(n)
    return results


def run_local(jobs: list[Job], workers: int | None, progress: Progress, results: list | None = None,
              on_result=None) -> tuple[list, int]:
    """Every job on a process pool of ``workers`` (in this process for 1); results in job order.

    On Ctrl-C the worker processes are killed, not awaited: the executor's own
    shutdown would wait for the runs in progress (minutes for long runs).  ``results`` and
    ``on_result``: as :func:`_in_job_order` takes them (``jobs`` then those not done yet).
    """
    workers = max(1, min(workers or os.cpu_count() or 1, len(jobs)))
    if workers == 1:
        return _in_job_order((run_job(job) for job in jobs), len(jobs), progress, results, on_result), workers
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    from runtime.sim.workers import worker_init

    pool = ProcessPoolExecutor(workers, initializer=worker_init, initargs=(os.getpid(),))
    futures = [pool.submit(run_job, job) for job in jobs]
    try:
        results = _in_job_order((fut.result() for fut in as_completed(futures)), len(jobs), progress, results,
                                on_result)
    except BaseException as exc:
        # No public API ends the running workers (Python 3.14's terminate_workers); the
        # executor's process table has been there since 3.2.  Its manager thread then fails
        # every pending future as broken; a future cancelled here first made that thread
        # raise InvalidStateError (a traceback on stderr after Ctrl-C, now and then), so
        # none is cancelled.
        for proc in list((getattr(pool, "_processes", None) or {}).values()):
            proc.terminate()
        pool.shutdown(wait=True)
        if isinstance(exc, BrokenProcessPool):
            raise EngineError("a worker process died (killed, or out of memory): the sweep is incomplete",
                              EXIT_FAULT) from None
        raise
    pool.shutdown(wait=True)
    return results, workers


#: How long to wait for a Dask scheduler to answer and to have a worker.
DASK_TIMEOUT_S = 10.0


def _dask_client(address: str):
    """A ``distributed.Client`` for ``address``, or :class:`EngineError` in one line, at once if we can."""
    import socket

    from distributed import Client
    from distributed.comm.addressing import parse_address, parse_host_port

    try:
        scheme, location = parse_address(address)
        if scheme not in ("tcp", "tls"):
            raise ValueError(f"protocol {scheme!r}")
        host, port = parse_host_port(location)
    except (ValueError, TypeError) as exc:
        raise EngineError(f"--dask {excerpt(address)}: not a scheduler address ({exc}); "
                          "expected tcp://HOST:PORT (or tls://)") from None
    if scheme == "tcp":
        # distributed retries a refused connection until its timeout (a scheduler may be starting);
        # nothing listening is known at once.
        try:
            socket.create_connection((host, port), timeout=DASK_TIMEOUT_S).close()
        except ConnectionRefusedError:
            raise EngineError(f"cannot reach the Dask scheduler {address!r}: connection refused "
                              "(is a scheduler running there?)") from None
        except OSError:
            pass  # slower failures: the client says what they are
    try:
        client = Client(address, timeout=f"{DASK_TIMEOUT_S}s")
    except Exception as exc:  # noqa: BLE001 - an OSError, a TimeoutError or a handshake error
        raise EngineError(f"cannot reach the Dask scheduler {address!r}: {exc}") from None
    try:
        client.wait_for_workers(1, timeout=DASK_TIMEOUT_S)
    except Exception:  # noqa: BLE001 - distributed raises TimeoutError (of its own version)
        client.close()
        raise EngineError(f"the Dask scheduler {address!r} has no workers (waited {DASK_TIMEOUT_S:g} s); "
                          "start some with: dask worker ADDRESS --nthreads 1") from None
    return client


def run_dask(jobs: list[Job], address, progress: Progress, results: list | None = None,
             on_result=None) -> tuple[list, int]:
    """Every job on the Dask cluster at ``address`` (a scheduler address or a ``distributed.Client``).

    ``results`` and ``on_result``: as :func:`_in_job_order` takes them; the results are taken, and
    the journal written, in this process, not on the workers.
    """
    from distributed import Client, as_completed

    client = address if isinstance(address, Client) else _dask_client(address)
    try:
        workers = sum(client.nthreads().values()) or 1
        futures = client.map(run_job, jobs, pure=False)
        try:
            results = _in_job_order((fut.result() for fut in as_completed(futures)), len(jobs), progress, results,
                                    on_result)
        except BaseException as exc:
            client.cancel(futures)
            if isinstance(exc, Exception):  # KilledWorker, a lost scheduler: not a traceback
                raise EngineError(f"the sweep failed on the Dask cluster: {type(exc).__name__}: {exc}",
                                  EXIT_FAULT) from None
            raise
        return results, workers
    finally:
        if client is not address:
            client.close()


# --------------------------------------------------------------------------------------
# Records and summary


def records(spec: SweepSpec, samples: list[dict], jobs: list[Job], results: list) -> list[dict]:
    """One flat record per run, in run order: index, sample, controller, case, parameters, metrics, passed."""
    # Every record has the same keys, in the order of a run that worked (a failed run has
    # fewer metrics, and a CSV has one header): those of the first complete run, then any other.
    names: dict = {}
    for _index, metrics, _wall in sorted(results, key=lambda r: r[1].get("error") is not None):
        names.update(dict.fromkeys(k for k in metrics if k not in ("controller", "case", "error")))
    # Every run failed: the judged metrics are still columns (empty), not missing keys.
    names.update(dict.fromkeys(k for k in ("transport", *METRICS, "diverged", "runaway") if k not in names))
    names["error"] = None
    out = []
    for job, (index, metrics, _wall) in zip(jobs, results):
        rec = {"run": index, "sample": job.sample, "controller": job.controller, "case": job.case}
        for key in spec.parameters:
            rec[key] = samples[job.sample][key]
        for k in names:
            rec[k] = metrics.get(k)
        value = metrics.get(spec.metric)
        ok = not metrics.get("diverged") and _finite(value)
        if spec.bound is not None:
            ok = ok and value <= spec.bound
        rec["passed"] = bool(ok)
        out.append(rec)
    return out


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _judged(x) -> float:
    """A metric as the summary ranks it: a missing or NaN value (a failed run) is the worst, +inf."""
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) and not math.isnan(x) else math.inf


def median(values) -> float:
    """The median (the mean of the middle two for an even count)."""
    v = sorted(values)
    n = len(v)
    mid = v[n // 2]
    return mid if n % 2 else (v[n // 2 - 1] + mid) / 2.0


def _ranks(x):
    import numpy as np

    x = np.asarray(x, dtype=float)
    order = np.argsort(x, kind="mergesort")
    ranks = np.empty(len(x))
    ranks[order] = np.arange(len(x), dtype=float)
    # Ties share their mean rank.
    for v in np.unique(x):
        tie = x == v
        if tie.sum() > 1:
            ranks[tie] = ranks[tie].mean()
    return ranks


def spearman(x, y) -> float | None:
    """Rank correlation of two sequences (None when either is constant or shorter than 3)."""
    import numpy as np

    if len(x) < 3:
        return None
    rx, ry = _ranks(x), _ranks(y)
    if rx.std() == 0.0 or ry.std() == 0.0:
        return None
    return float(np.corrcoef(rx, ry)[0, 1])


def summarize(spec: SweepSpec, recs: list[dict]) -> dict:
    """Pass rate, worst run and per-parameter sensitivity, per controller and case."""
    metric = spec.metric
    groups: dict[tuple[str, int], list[dict]] = {}
    for r in recs:
        groups.setdefault((r["controller"], r["case"]), []).append(r)
    per_group = []
    for (name, case), rs in groups.items():
        values = [_judged(r[metric]) for r in rs]
        worst = max(range(len(rs)), key=lambda i: values[i])
        sens = {}
        for key in spec.parameters:
            xs = [r[key] for r in rs]
            if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in xs):
                rho = spearman(xs, values)
                sens[key] = {"spearman": rho}
            else:  # a choice of names: the median metric per value
                by: dict = {}
                for x, v in zip(xs, values):
                    by.setdefault(str(x), []).append(v)
                sens[key] = {"median_by_value": {k: median(v) for k, v in by.items()}}
        per_group.append({
            "controller": name, "case": case, "runs": len(rs),
            "passed": sum(r["passed"] for r in rs), "pass_rate": sum(r["passed"] for r in rs) / len(rs),
            "median": median(values),
            "worst": {"run": rs[worst]["run"], metric: values[worst],
                      "parameters": {k: rs[worst][k] for k in spec.parameters}},
            "sensitivity": sens,
        })
    total_passed = sum(r["passed"] for r in recs)
    return {"metric": metric, "bound": spec.bound, "runs": len(recs), "passed": total_passed,
            "pass_rate": total_passed / len(recs) if recs else None, "groups": per_group}


def format_table(spec: SweepSpec, recs: list[dict]) -> str:
    keys = spec.parameters
    other = "steady_max_error_m" if spec.metric == "rms_error_m" else "rms_error_m"  # not the metric twice
    head = ["run", "controller", "case", *keys, spec.metric, other, "diverged", "passed"]
    rows = [[str(r["run"]), r["controller"], str(r["case"]), *[_cell(r[k]) for k in keys],
             _cell(r[spec.metric]), _cell(r.get(other)), str(r.get("diverged")), str(r["passed"])]
            for r in recs]
    widths = [max(len(h), *(len(row[i]) for row in rows)) if rows else len(h) for i, h in enumerate(head)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(head, widths)), "  ".join("-" * w for w in widths)]
    lines += ["  ".join(c.rjust(w) for c, w in zip(row, widths)) for row in rows]
    return "\n".join(lines)


def _cell(x) -> str:
    if isinstance(x, float):
        return f"{x:.4g}"
    return "—" if x is None else str(x)


def format_summary(summary: dict, spec: SweepSpec) -> str:
    bound = "" if spec.bound is None else f" <= {spec.bound:g}"
    lines = [f"{summary['runs']} runs, {summary['passed']} passed (not diverged{bound}): "
             f"{100 * summary['pass_rate']:.1f} %"]
    for g in summary["groups"]:
        w = g["worst"]
        params = ", ".join(f"{k}={_cell(v)}" for k, v in w["parameters"].items())
        lines.append(f"  {g['controller']:6s} case {g['case']}: pass {100 * g['pass_rate']:5.1f} %, "
                     f"median {_cell(g['median'])}, worst {_cell(w[spec.metric])} (run {w['run']}"
                     + (f": {params}" if params else "") + ")")
        for key, s in g["sensitivity"].items():
            if "spearman" in s:
                rho = s["spearman"]
                lines.append(f"      {key}: rank correlation with {spec.metric} "
                             + ("—" if rho is None else f"{rho:+.2f}"))
            else:
                lines.append(f"      {key}: median {spec.metric} by value "
                             + ", ".join(f"{k} {_cell(v)}" for k, v in s["median_by_value"].items()))
    return "\n".join(lines)


def write_csv(recs: list[dict], stream) -> None:
    if not recs:
        return
    w = csv.DictWriter(stream, fieldnames=list(recs[0]), lineterminator="\n")
    w.writeheader()
    for r in recs:
        w.writerow({k: ("" if v is None else repr(v) if isinstance(v, float) else v) for k, v in r.items()})


def write_figure(spec: SweepSpec, recs: list[dict], path: Path) -> Path:
    """The metric against each numeric parameter, one panel per parameter, a colour per controller."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [k for k in spec.parameters
            if all(isinstance(r[k], (int, float)) and not isinstance(r[k], bool) for r in recs)] or [None]
    n = len(keys)
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
    markers = dict(zip(spec.cases, "osD^"))
    finite = [r[spec.metric] for r in recs if _finite(r[spec.metric])]
    # A log axis hides zeros (valve_saturated_fraction is 0 in a sweep that never saturates).
    log = bool(finite) and min(finite) > 0.0
    # Failed runs (no metric, or NaN/inf) are drawn as crosses in a row above the others, not dropped.
    if not finite:
        y_lost = 1.0
    elif log:
        y_lost = max(finite) * 3.0
    else:
        y_lost = max(finite) + 0.1 * ((max(finite) - min(finite)) or abs(max(finite)) or 1.0)
    for ax, key in zip(axes.flat, keys):
        lost_label = "failed: no finite metric"
        for ci, name in enumerate(spec.controllers):
            for case in spec.cases:
                rs = [r for r in recs if r["controller"] == name and r["case"] == case]
                xs = [r[key] if key else r["sample"] for r in rs if _finite(r[spec.metric])]
                ys = [r[spec.metric] for r in rs if _finite(r[spec.metric])]
                ax.scatter(xs, ys, s=12, color=f"C{ci}", marker=markers[case], alpha=0.7,
                           label=f"{name}, case {case}")
                lost = [r[key] if key else r["sample"] for r in rs if not _finite(r[spec.metric])]
                if lost:
                    ax.scatter(lost, [y_lost] * len(lost), s=24, color=f"C{ci}", marker="x", label=lost_label)
                    lost_label = "_nolegend_"
        if spec.bound is not None:
            ax.axhline(spec.bound, color="k", lw=0.8, ls="--", label="bound")
        if log:
            ax.set_yscale("log")
        ax.set_xlabel(key or "sample")
        ax.set_ylabel(spec.metric)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    per_row = 2 * cols  # as many legend entries a row as the figure is wide for
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), per_row), fontsize=7, frameon=False)
    fig.suptitle(f"{Path(spec.source).name}: {len(recs)} runs", fontsize=10)
    legend_rows = (len(labels) - 1) // per_row + 1
    fig.tight_layout(rect=(0, min(0.4, (0.05 + 0.035 * legend_rows) / rows), 1, 1))
    fig.savefig(path, dpi=110, format="png")  # the format said: --out writes to a temporary name first
    plt.close(fig)
    return path


def sweep(spec: SweepSpec, *, config_path=None, sets=(), dask=None, jobs: int | None = None,
          progress: bool = False, journal: Journal | None = None) -> dict:
    """Plan, run and summarise ``spec``: ``{"spec", "runs", "summary", "timing"}`` (timing alone varies).

    With a :class:`Journal`, the runs it holds already are not run again, and each new run's
    outcome is appended to it as it arrives.
    """
    samples, work = plan(spec, config_path, sets, progress=progress)
    results: list = [None] * len(work)
    on_result = None
    if journal is not None:
        for index, outcome in journal.begin(len(work)).items():
            results[index] = outcome
        on_result = journal.write
    todo = [job for job in work if results[job.index] is None]
    resumed = len(work) - len(todo)
    bar = Progress(len(work), progress)
    if resumed:
        bar.update(resumed)
    wall0 = time.perf_counter()
    try:
        if not todo:  # every run is in the journal: no engine to start (nor a cluster to reach)
            engine, workers = ("dask" if dask is not None else "process pool"), 0
        elif dask is not None:
            results, workers = run_dask(todo, dask, bar, results, on_result)
            engine = "dask"
        else:
            results, workers = run_local(todo, jobs, bar, results, on_result)
            engine = "process pool"
    finally:
        bar.close()
    wall = time.perf_counter() - wall0
    recs = records(spec, samples, work, results)
    # The runs of this invocation: a resumed sweep's earlier runs took their time in another.
    run_sum = sum(results[job.index][2] for job in todo)
    ran = len(todo)
    timing = {"engine": engine, "workers": workers, "wall_s": wall, "run_time_sum_s": run_sum,
              "wall_per_run_s": wall / ran if ran else None,
              # Worker time beyond the runs themselves, per run: dispatch, pickling, start-up.
              "overhead_per_run_s": (wall * workers - run_sum) / ran if ran else None,
              # Runs taken from the journal of an interrupted sweep (--resume), not run here.
              "resumed_runs": resumed}
    return {"spec": spec.as_dict(), "runs": recs, "summary": summarize(spec, recs), "timing": timing,
            # What the spec alone does not say: the file the runs start from and the --set items.
            "base_config": {"path": str(config_path_of(spec, config_path)), "sets": list(sets)}}


# --------------------------------------------------------------------------------------
# The journal of --out: the runs done so far, for --resume

#: In ``--out DIR``: one JSON line of header, then one line per finished run, in the order they finish.
JOURNAL_NAME = "runs.partial.jsonl"
JOURNAL_FORMAT = 1
#: The header's keys that must match for a journal to be resumed (the others only inform).
JOURNAL_IDENTITY = ("format", "version", "spec_sha256", "config", "config_sha256", "sets")


class JournalError(Exception):
    """A journal that cannot be used (another sweep's, damaged, or there without --resume): one line, exit 2."""


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("arcnn-hil")
    except PackageNotFoundError:
        return "unknown"


def _sha256(data: bytes) -> str:
    import hashlib

    return hashlib.sha256(data).hexdigest()


def spec_digest(spec: SweepSpec) -> str:
    """A hash of the spec as parsed (its order included: it orders the grid and the draws), not of its path."""
    d = spec.as_dict()
    d.pop("source")
    try:
        text = json.dumps(d, default=repr)
    except (TypeError, ValueError):  # keys JSON cannot hold
        text = repr(d)
    return _sha256(text.encode())


def journal_header(spec: SweepSpec, config_path=None, sets=()) -> dict:
    """What a journal's sweep is: the spec's hash, the base configuration file and its hash, --set, version."""
    path = config_path_of(spec, config_path).resolve()
    try:
        digest = _sha256(path.read_bytes())
    except OSError:
        digest = None  # the planning says why it cannot read it, before a run
    return {"journal": "arcnn-hil sweep", "format": JOURNAL_FORMAT, "version": _version(), "spec": spec.source,
            "spec_sha256": spec_digest(spec), "config": str(path), "config_sha256": digest, "sets": list(sets),
            "runs": run_count(spec)}


def _short(value, limit: int = 120) -> str:
    """A header value as a message shows it: a string as it is, a hash by its first digits, others as JSON."""
    if isinstance(value, str) and len(value) == 64 and all(c in "0123456789abcdef" for c in value):
        return value[:12]
    try:
        text = value if isinstance(value, str) else json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    return _cut(text, limit)


class Journal:
    """The runs of a sweep with ``--out`` done so far, in ``DIR/runs.partial.jsonl``.

    Written by the calling process as results arrive (append, flush per run: a killed process loses at
    most the run it was writing, and the kernel keeps what was flushed), never by workers.  Each run's
    line holds its index, its wall time and its metrics, strictly JSON (a non-finite number ``null``,
    with ``nonfinite`` saying what it stood for), so that a resumed sweep rebuilds the very records.
    """

    def __init__(self, path: Path, header: dict):
        self.path, self.header = path, header
        self.done: dict[int, tuple] = {}  # run index -> (index, metrics, wall time)
        self.notes: list[str] = []
        self.written = 0  # runs appended by this invocation
        self.created = False  # this invocation wrote the header (a fresh journal)
        self._keep: int | None = None  # bytes of an existing journal to keep (up to its last whole line)
        self._newline = False  # the last kept line lacks its newline
        self._fh = None
        self.failed: OSError | None = None  # why appending stopped

    @property
    def runs(self) -> int:
        """The runs the journal holds now."""
        return len(self.done) + self.written

    @classmethod
    def load(cls, out_dir: Path, header: dict, resume: bool) -> Journal:
        """The journal of ``out_dir`` for the sweep ``header`` names; :class:`JournalError` if unusable."""
        path = Path(out_dir) / JOURNAL_NAME
        journal = cls(path, header)
        exists = path.is_symlink() or path.exists()
        if exists and not path.is_file():
            raise JournalError(f"--out {out_dir}: {path.name} exists and is not a file")
        if not resume:
            if exists:
                raise JournalError(f"--out {out_dir}: {path.name} holds the runs of an unfinished sweep; "
                                   "add --resume to go on with them, or remove it to start again")
            return journal
        if not exists:
            journal.notes.append(f"--resume: no journal ({path.name}) in {out_dir}: the sweep starts from "
                                 "its first run")
            return journal
        journal._read()
        return journal

    def _damaged(self, number: int, why: str) -> JournalError:
        return JournalError(f"--resume: {self.path}: line {number} is damaged ({why}); the sweep cannot be "
                            "resumed from it (remove it to start again)")

    def _read(self) -> None:
        try:
            data = self.path.read_bytes()
        except OSError as exc:
            raise JournalError(f"--resume: cannot read {self.path}: {exc.strerror or exc}") from None
        lines = data.splitlines(keepends=True)
        offset = 0
        for number, raw in enumerate(lines, 1):
            last_torn = number == len(lines) and not raw.endswith(b"\n")
            try:
                item = json.loads(raw.decode("utf-8"))
                if number == 1:
                    self._check_header(item)
                else:
                    self._take(item)
            except JournalError:
                raise
            except (ValueError, TypeError, KeyError, AttributeError) as exc:
                if not last_torn:
                    raise self._damaged(number, excerpt(str(exc), 120)) from None
                # Killed while writing this line: what it held is run again.
                self.notes.append(f"--resume: {self.path}: ignored its last line ({number}), cut off when the "
                                  "sweep was stopped" + ("; that run is run again" if number > 1 else ""))
                break
            offset += len(raw)
            self._newline = not raw.endswith(b"\n")
        if offset == 0:  # not even the header whole: a journal of nothing (begin() writes it anew)
            return
        self._keep = offset

    def _check_header(self, item) -> None:
        if not isinstance(item, dict) or item.get("journal") != "arcnn-hil sweep":
            raise ValueError("not the header of a sweep's journal")
        names = {"format": "the journal format", "version": "the package version", "spec_sha256": "the spec",
                 "config": "the configuration file", "config_sha256": "the configuration file's content",
                 "sets": "the --set items"}
        differ = [f"{names[k]} ({_short(item.get(k))} there, {_short(self.header.get(k))} here)"
                  for k in JOURNAL_IDENTITY if item.get(k) != self.header.get(k)]
        if differ:
            raise JournalError(f"--resume: {self.path} is the journal of another sweep: " + "; ".join(differ)
                               + "; remove it, or use another --out")

    def _take(self, item) -> None:
        if not isinstance(item, dict):
            raise ValueError("not a run's record")
        index, metrics, wall = item["run"], item["metrics"], item["wall_s"]
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < self.header["runs"]:
            raise ValueError(f"run {index!r} is not a run of this sweep")
        if not isinstance(metrics, dict) or isinstance(wall, bool) or not isinstance(wall, (int, float)):
            raise ValueError("not a run's record")
        if index in self.done:
            raise ValueError(f"run {index} is there twice")
        for key, text in (item.get("nonfinite") or {}).items():
            if metrics.get(key) is not None or text not in ("nan", "inf", "-inf"):
                raise ValueError(f"nonfinite {key!r}: {text!r}")
            metrics[key] = float(text)
        self.done[index] = (index, metrics, float(wall))

    def begin(self, n_jobs: int) -> dict[int, tuple]:
        """Open the journal to append to (a fresh one gets its header); the runs it holds, by index."""
        if self._keep is None:
            self._fh = self.path.open("w", encoding="utf-8", newline="\n")
            self.created = True
            self._fh.write(jsonsafe.dumps(self.header) + "\n")
        else:
            os.truncate(self.path, self._keep)  # a cut-off last line goes: the next run's starts clean
            self._fh = self.path.open("a", encoding="utf-8", newline="\n")
            if self._newline:
                self._fh.write("\n")
        self._fh.flush()
        assert all(i < n_jobs for i in self.done)  # the header's run count is the spec's
        return dict(self.done)

    def write(self, outcome: tuple) -> None:
        """Append one run's outcome ``(index, metrics, wall time)`` and flush it.

        A journal that cannot be written (the disk full) is given up with one line on stderr: the
        sweep goes on, as it would without ``--out``'s journal; only its safety net is gone.
        """
        if self.failed is not None:
            return
        index, metrics, wall = outcome
        line = {"run": index, "wall_s": wall, "metrics": metrics}
        nonfinite = {k: t for k, v in metrics.items() if (t := jsonsafe.nonfinite_text(v)) is not None}
        if nonfinite:
            line["nonfinite"] = nonfinite
        try:
            self._fh.write(jsonsafe.dumps(line, default=str) + "\n")
            self._fh.flush()
        except OSError as exc:
            self.failed = exc
            print(f"arcnn-hil sweep: cannot write the journal {self.path}: {exc.strerror or exc}; the sweep "
                  f"goes on without it (it keeps the {self.runs} run(s) written before)", file=sys.stderr)
            return
        self.written += 1

    def close(self) -> None:
        if self._fh is not None:
            fh, self._fh = self._fh, None
            try:
                fh.close()
            except OSError:  # what a full disk did not take: said by write() already
                pass

    def remove(self) -> None:
        self.close()
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass

    def discard_if_empty(self) -> bool:
        """Remove a journal this invocation made and no run reached (a cluster not there, say)."""
        if self.created and self.runs == 0:
            self.remove()
            return True
        self.close()
        return False


# --------------------------------------------------------------------------------------
# The command


def cmd_sweep(args) -> int:
    from runtime.app import check_arguments

    spec = read_spec(args.spec)
    check_arguments(args)  # --jobs >= 1
    if args.dask is not None:
        try:
            import distributed  # noqa: F401
        except ImportError:
            print("arcnn-hil sweep: --dask needs the optional extra: pip install 'arcnn-hil[dask]'",
                  file=sys.stderr)
            return EXIT_CONFIG
        if args.jobs is not None:  # the cluster's workers run the sweep: say so, rather than ignore it
            print(f"arcnn-hil sweep: --jobs {args.jobs} does nothing with --dask (the cluster's workers run "
                  "the runs)", file=sys.stderr)
    out_dir = None
    resume = getattr(args, "resume", False)
    if resume and not args.out:
        raise ConfigError("--resume", "needs --out DIR: the journal of the runs done is kept there")
    if args.out:  # before the runs: a sweep of an hour must not end in "cannot write there"
        out_dir = Path(args.out)
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
            if not os.access(out_dir, os.W_OK | os.X_OK):
                raise PermissionError(f"{out_dir}: not writable")
            for name in OUT_FILES:  # runs.csv a directory, say: found now, not after the runs
                target = out_dir / name
                if target.is_symlink() or target.exists():
                    if not target.is_file():
                        raise OSError(f"{target}: exists and is not a file")
                    if not os.access(target, os.W_OK):
                        raise OSError(f"{target}: not writable")
        except OSError as exc:
            raise ConfigError("--out", f"cannot write the results there: {exc.strerror or exc}") from None
    journal = None
    if out_dir is not None:  # before the planning too: another sweep's journal is said at once
        try:
            journal = Journal.load(out_dir, journal_header(spec, args.config, args.sets or ()), resume)
        except JournalError as exc:
            print(f"arcnn-hil sweep: {exc}", file=sys.stderr)
            return EXIT_CONFIG
        for note in journal.notes:
            print(f"arcnn-hil sweep: {note}", file=sys.stderr)
    for item in args.sets or ():
        # The documented order puts the sample last: a --set of a swept key changes nothing, say so.
        key = ".".join(parse_set(item)[0])
        hit = next((k for k in spec.parameters if key == k or key.startswith(k + ".") or k.startswith(key + ".")),
                   None)
        if hit is not None:
            print(f"arcnn-hil sweep: --set {excerpt(item)}: the sweep sets {hit} in every run (the sample wins)",
                  file=sys.stderr)
    show = not args.quiet and sys.stderr.isatty()
    write_error = None
    try:
        try:
            out = sweep(spec, config_path=args.config, sets=args.sets or (), dask=args.dask, jobs=args.jobs,
                        progress=show, journal=journal)
        except EngineError as exc:
            print(f"arcnn-hil sweep: {exc}", file=sys.stderr)
            if journal is not None and not journal.discard_if_empty():
                print(f"arcnn-hil sweep: {_journal_kept(journal, args)}", file=sys.stderr)
            return exc.exit_code
        if out_dir is not None:  # first: a reader of stdout that stops early (`| head`) must not cost the files
            try:
                write_out(out_dir, spec, out)
            except OSError as exc:  # the disk full, the folder removed during the runs: one line, not a traceback
                write_error = exc
            else:
                journal.remove()  # the four files hold every run now
    except KeyboardInterrupt:
        if journal is not None and not journal.discard_if_empty() and journal.path.exists():
            print(f"arcnn-hil sweep: {_journal_kept(journal, args)}", file=sys.stderr)
        raise
    finally:
        if journal is not None:
            journal.close()
    recs, summary, timing = out["runs"], out["summary"], out["timing"]
    if args.json:
        jsonsafe.dump(out, sys.stdout, indent=1, default=str)
        sys.stdout.write("\n")
    elif args.csv:
        write_csv(recs, sys.stdout)
    else:
        print(format_table(spec, recs))
        print()
        print(format_summary(summary, spec))
    failed = [r for r in recs if r["error"] is not None]
    if failed:  # said even with --quiet: these runs have no metrics
        print(f"arcnn-hil sweep: {len(failed)} run(s) failed with an error (recorded as diverged); first: "
              f"run {failed[0]['run']}: {failed[0]['error']}", file=sys.stderr)
    if not args.quiet:
        ran = len(recs) - timing["resumed_runs"]
        resumed = f", {timing['resumed_runs']} more from the journal" if timing["resumed_runs"] else ""
        per_run = (f", {1e3 * timing['wall_per_run_s']:.1f} ms a run, overhead "
                   f"{1e3 * timing['overhead_per_run_s']:.1f} ms a run" if ran else "")
        print(f"  {ran} run(s) on {timing['engine']} ({timing['workers']} worker(s)) in "
              f"{timing['wall_s']:.2f} s wall{per_run}{resumed}", file=sys.stderr)
    if write_error is not None:
        print(f"arcnn-hil sweep: --out {out_dir}: cannot write the results: "
              f"{write_error.strerror or write_error} (the results are on stdout only; "
              f"{_journal_kept(journal, args)})", file=sys.stderr)
        return EXIT_FAULT
    if out_dir is not None and not args.quiet:
        print(f"wrote {', '.join(OUT_FILES)} to {out_dir}", file=sys.stderr)
    return EXIT_OK


def _journal_kept(journal: Journal, args) -> str:
    """Where the runs done are kept, and the command that goes on with them."""
    import shlex

    cmd = ["arcnn-hil", "sweep", str(args.spec)]
    if args.config:
        cmd += ["--config", str(args.config)]
    for item in args.sets or ():
        cmd += ["--set", item]
    cmd += ["--out", str(args.out)]
    if args.dask is not None:
        cmd += ["--dask", str(args.dask)]
    if args.jobs is not None:
        cmd += ["--jobs", str(args.jobs)]
    total = journal.header["runs"]
    return (f"{journal.runs} of {total} run(s) are kept in {journal.path}; resume with: "
            f"{shlex.join([*cmd, '--resume'])}")


#: What ``--out DIR`` writes.
OUT_FILES = ("runs.csv", "runs.json", "summary.json", "sweep.png")


def write_out(out_dir: Path, spec: SweepSpec, out: dict) -> None:
    """The files of ``--out``, all or none: each written beside its name first, then renamed over it.

    Files of an earlier sweep in ``out_dir`` are therefore never left half-written nor mixed with this
    sweep's (an interrupt or a full disk while writing leaves them as they were).
    """
    recs = out["runs"]
    buf = io.StringIO()
    write_csv(recs, buf)
    texts = {"runs.csv": buf.getvalue(),
             "runs.json": jsonsafe.dumps(recs, indent=1, default=str) + "\n",
             "summary.json": jsonsafe.dumps({k: out[k] for k in ("spec", "summary", "timing", "base_config")},
                                            indent=1, default=str) + "\n"}
    temps = {name: out_dir / f".{name}.{os.getpid()}.tmp" for name in OUT_FILES}
    try:
        for name, text in texts.items():
            temps[name].write_text(text)
        write_figure(spec, recs, temps["sweep.png"])
        for name in OUT_FILES:
            os.replace(temps[name], out_dir / name)
    finally:
        for path in temps.values():
            try:
                path.unlink()
            except OSError:
                pass
