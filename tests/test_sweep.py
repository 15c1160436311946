"""`arcnn-hil sweep` (runtime/sim/sweep.py): the spec, the draws, the engines, the command."""
from __future__ import annotations

import json
import math

import pytest
import yaml

from runtime.app import EXIT_CONFIG, EXIT_OK
from runtime.cli import main
from runtime.config.yamlsafe import ConfigFileError
from runtime.errors import ConfigError
from conftest import reaped
from runtime.sim import sweep as sw

SMALL = {  # 2 controllers x 1 case x 3 samples = 6 runs of 2 s, direct
    "controllers": ["arc", "pid"],
    "cases": [4],
    "transport": "direct",
    "fixed": {"sim.duration_s": 2.0, "sim.steady_start_s": 1.0},
    "bound": 1.0e-3,
    "monte_carlo": {"samples": 3, "seed": 7, "parameters": {
        "plant.mass_kg": {"distribution": "uniform", "low": 30.0, "high": 50.0},
        "plant.bulk_modulus_pa": {"distribution": "log-uniform", "low": 1.0e8, "high": 4.0e8},
        "plant.substeps": {"distribution": "choice", "values": [1, 2]},
    }},
}


def spec_of(data, source="spec.yaml"):
    return sw.parse_spec(data, source)


def write_spec(tmp_path, data, name="spec.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


# --- the spec ---------------------------------------------------------------------------


@pytest.mark.parametrize("mutate, key, words", [
    (lambda d: d.update(metrc="rms_error_m"), "metrc", "did you mean 'metric'"),
    (lambda d: d["monte_carlo"]["parameters"]["plant.mass_kg"].update(distribution="gauss"),
     "monte_carlo.parameters.plant.mass_kg.distribution", "not one of"),
    (lambda d: d["monte_carlo"]["parameters"]["plant.mass_kg"].update(high=10.0),
     "monte_carlo.parameters.plant.mass_kg.high", "must be above low"),
    (lambda d: d["monte_carlo"]["parameters"]["plant.bulk_modulus_pa"].update(low=0.0),
     "monte_carlo.parameters.plant.bulk_modulus_pa.low", "must be > 0"),
    (lambda d: d["monte_carlo"].update(samples=0), "monte_carlo.samples", "integer >= 1"),
    (lambda d: d.update(controllers=["arcnn", "lqr"]), "controllers[1]", "not one of"),
    (lambda d: d.update(grid={"plant.mass_kg": [40.0]}), "plant.mass_kg", "swept twice"),
    (lambda d: d.update(metric="wall_time_s"), "metric", "not one of"),
])
def test_bad_specs_name_their_key(mutate, key, words):
    d = json.loads(json.dumps(SMALL))
    mutate(d)
    with pytest.raises(ConfigFileError) as e:
        spec_of(d)
    assert e.value.key_path == key and words in str(e.value)
    assert str(e.value).startswith("spec.yaml: ")


def test_draws_follow_the_seed_and_stay_in_their_ranges():
    d = json.loads(json.dumps(SMALL))
    d["monte_carlo"]["samples"] = 400
    d["monte_carlo"]["parameters"]["plant.coulomb_friction_n"] = {
        "distribution": "normal", "mean": 10.0, "std": 5.0, "min": 0.0}
    a, b = sw.draw(spec_of(d)), sw.draw(spec_of(d))
    assert a == b
    d["monte_carlo"]["seed"] = 8
    assert sw.draw(spec_of(d)) != a
    mass = [s["plant.mass_kg"] for s in a]
    k = [s["plant.bulk_modulus_pa"] for s in a]
    f = [s["plant.coulomb_friction_n"] for s in a]
    assert 30.0 <= min(mass) and max(mass) <= 50.0 and max(mass) - min(mass) > 15.0
    assert 1e8 <= min(k) and max(k) <= 4e8
    # Log-uniform: as many draws below the geometric mean (2e8) as above.
    assert 150 < sum(x < 2e8 for x in k) < 250
    assert min(f) == 0.0 and 9.0 < sorted(f)[200] < 11.0  # clipped at min, median near the mean
    assert {s["plant.substeps"] for s in a} == {1, 2}


def test_grid_times_draws_in_order():
    spec = spec_of({"grid": {"controllers.pid.kp": [1.0, 2.0], "plant.mass_kg": [30.0, 40.0, 50.0]},
                    "monte_carlo": {"samples": 2, "seed": 1, "parameters": {
                        "plant.coulomb_friction_n": {"distribution": "uniform", "low": 5.0, "high": 15.0}}}})
    samples = sw.samples_of(spec)
    assert len(samples) == 12
    assert [(s["controllers.pid.kp"], s["plant.mass_kg"]) for s in samples[::2]] == \
        [(1.0, 30.0), (1.0, 40.0), (1.0, 50.0), (2.0, 30.0), (2.0, 40.0), (2.0, 50.0)]
    assert samples[0]["plant.coulomb_friction_n"] == samples[2]["plant.coulomb_friction_n"]  # common draws


def test_every_run_is_validated_before_any_runs():
    d = json.loads(json.dumps(SMALL))
    d["monte_carlo"]["parameters"]["plant.mass_kg"] = {"distribution": "uniform", "low": -5.0, "high": 1.0}
    with pytest.raises(ConfigError) as e:
        sw.plan(spec_of(d))
    assert e.value.key_path == "plant.mass_kg" and "out of range" in str(e.value) and "sample 0" in str(e.value)
    d["monte_carlo"]["parameters"] = {"plant.mas_kg": {"distribution": "uniform", "low": 30.0, "high": 50.0}}
    with pytest.raises(ConfigError) as e:
        sw.plan(spec_of(d))
    assert e.value.key_path == "plant.mas_kg" and "did you mean 'mass_kg'" in str(e.value)


def test_plan_rounds_integer_fields_and_applies_fixed_keys():
    d = json.loads(json.dumps(SMALL))
    d["monte_carlo"]["parameters"]["plant.substeps"] = {"distribution": "uniform", "low": 1.0, "high": 4.0}
    samples, jobs = sw.plan(spec_of(d))
    assert len(jobs) == 6 and [j.index for j in jobs] == list(range(6))
    assert [(j.sample, j.controller) for j in jobs] == [(0, "arc"), (0, "pid"), (1, "arc"), (1, "pid"),
                                                        (2, "arc"), (2, "pid")]
    for j in jobs:
        s = samples[j.sample]
        assert isinstance(s["plant.substeps"], int) and j.cfg.plant.substeps == s["plant.substeps"]
        assert j.cfg.plant.mass_kg == s["plant.mass_kg"]
        assert j.cfg.sim.duration_s == 2.0 and j.transport == "direct"


def test_spearman():
    assert sw.spearman([1, 2, 3, 4], [10, 20, 30, 1000]) == pytest.approx(1.0)
    assert sw.spearman([1, 2, 3, 4], [4, 3, 2, 1]) == pytest.approx(-1.0)
    assert sw.spearman([1, 1, 1], [1, 2, 3]) is None
    assert sw.spearman([1, 2, 3, 4], [1, 3, 2, math.inf]) == pytest.approx(0.8)


# --- the engines ------------------------------------------------------------------------


def comparable(out):
    return {k: out[k] for k in ("spec", "runs", "summary")}


@pytest.fixture
def environment_restored():
    """distributed's nanny sets MALLOC_TRIM_THRESHOLD_ & co. in this process's environment; a real-time
    test after it would inherit them (malloc trimming under mlockall costs thousands of missed deadlines)."""
    import os

    saved = dict(os.environ)
    yield
    os.environ.clear()
    os.environ.update(saved)


def test_dask_local_cluster_gives_the_process_pool_results(environment_restored):
    distributed = pytest.importorskip("distributed", reason="the 'dask' extra is not installed")
    spec = spec_of(SMALL)
    pool = sw.sweep(spec, jobs=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        on_dask = sw.sweep(spec, dask=client)
    assert on_dask["timing"]["engine"] == "dask" and on_dask["timing"]["workers"] == 2
    assert pool["timing"]["engine"] == "process pool" and pool["timing"]["workers"] == 2
    assert comparable(on_dask) == comparable(pool)
    # And the runs are real: six of them, each its own plant, the metric a finite error.
    runs = pool["runs"]
    assert [r["run"] for r in runs] == list(range(6))
    assert len({r["plant.mass_kg"] for r in runs}) == 3
    assert all(0.0 < r["steady_max_error_m"] < 0.1 for r in runs)
    assert pool["summary"]["passed"] == sum(r["passed"] for r in runs)


def test_one_process_gives_the_pool_results():
    spec = spec_of(SMALL)
    assert comparable(sw.sweep(spec, jobs=1)) == comparable(sw.sweep(spec, jobs=2))


# --- the command ------------------------------------------------------------------------


def test_cli_json_csv_and_outputs(tmp_path, capsys):
    path = write_spec(tmp_path, SMALL)
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--json", "--jobs", "1", "--out", str(out)]) == EXIT_OK
    cap = capsys.readouterr()
    doc = json.loads(cap.out)
    assert len(doc["runs"]) == 6 and doc["summary"]["runs"] == 6
    assert "\r[" not in cap.err  # stderr is not a terminal here: no progress bar
    assert "6 run(s) on process pool" in cap.err
    assert {p.name for p in out.iterdir()} == {"runs.csv", "runs.json", "summary.json", "sweep.png"}
    assert json.loads((out / "runs.json").read_text()) == doc["runs"]
    assert main(["sweep", str(path), "--csv", "--jobs", "1", "--quiet"]) == EXIT_OK
    cap = capsys.readouterr()
    lines = cap.out.strip().splitlines()
    assert len(lines) == 7 and lines[0].startswith("run,sample,controller,case,plant.mass_kg")
    assert cap.err == ""


def test_cli_bad_key_path_exits_2_naming_it(tmp_path, capsys):
    d = json.loads(json.dumps(SMALL))
    d["fixed"]["plant.supply_presure_pa"] = 7e6
    assert main(["sweep", str(write_spec(tmp_path, d)), "--quiet"]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert "plant.supply_presure_pa: unknown key; did you mean 'supply_pressure_pa'" in err
    assert err.count("\n") == 1


def test_cli_set_overrides_the_config(tmp_path, capsys):
    d = json.loads(json.dumps(SMALL))
    d.pop("monte_carlo")
    d["controllers"] = ["pid"]
    path = write_spec(tmp_path, d)
    assert main(["sweep", str(path), "--json", "--jobs", "1", "--quiet"]) == EXIT_OK
    base = json.loads(capsys.readouterr().out)["runs"][0]
    assert main(["sweep", str(path), "--json", "--jobs", "1", "--quiet",
                 "--set", "controllers.pid.kp=1.0"]) == EXIT_OK
    changed = json.loads(capsys.readouterr().out)["runs"][0]
    assert changed["steady_max_error_m"] != base["steady_max_error_m"]


def test_set_path_makes_new_sections_and_refuses_to_set_inside_a_value():
    from runtime.errors import ConfigError
    from runtime.sim.sweep import set_path

    data = {"plant": {"mass_kg": 40.0}, "loop": None}
    out = set_path(set_path(data, "plant.friction.viscous", 1.0), "loop.period_s", 2e-3)
    assert out == {"plant": {"mass_kg": 40.0, "friction": {"viscous": 1.0}}, "loop": {"period_s": 2e-3}}
    assert data == {"plant": {"mass_kg": 40.0}, "loop": None}  # the input is not changed
    with pytest.raises(ConfigError) as err:
        set_path(data, "plant.mass_kg.x", 1.0)
    assert err.value.key_path == "plant.mass_kg.x" and "'mass_kg': it is a value" in err.value.message


# --- found from outside: hostile specs, failed runs, the engines' edges ------------------


@pytest.mark.parametrize("mutate, key, words", [
    # A list or a mapping as the distribution's name: not a name, and not hashable (was a traceback).
    (lambda d: d["monte_carlo"]["parameters"]["plant.mass_kg"].update(distribution=["uniform"]),
     "monte_carlo.parameters.plant.mass_kg.distribution", "['uniform'] is not one of"),
    (lambda d: d["monte_carlo"]["parameters"]["plant.mass_kg"].update(distribution={"a": 1}),
     "monte_carlo.parameters.plant.mass_kg.distribution", "is not one of"),
    # Too many runs: refused before a single draw (samples: 1e11 used to hang in the drawing).
    (lambda d: d["monte_carlo"].update(samples=10 ** 11), "monte_carlo.samples", "allowed at most 100000"),
    # The paper has no PID figure for case 4: every run would fail (and rank worst) however it did.
    (lambda d: d.update(metric="ratio_to_paper"), "metric", "the paper gives no figure for pid case 4"),
    (lambda d: d.update(monte_carlo=None, grid={f"plant.{k}": [1.0] * 10 for k in (
        "mass_kg", "coulomb_friction_n", "viscous_damping_n_s_m", "area1_m2", "area2_m2", "flow_gain")}),
     "grid", "2000000 runs"),
])
def test_more_bad_specs_name_their_key(mutate, key, words):
    d = json.loads(json.dumps(SMALL))
    mutate(d)
    with pytest.raises(ConfigFileError) as e:
        spec_of({k: v for k, v in d.items() if v is not None})
    assert e.value.key_path == key and words in str(e.value), str(e.value)


@pytest.mark.parametrize("grid, key, words", [
    # A path that goes on inside a value: said so (was "plant.mass_kg: expected a number, got {'x': None}").
    ({"plant.mass_kg.x": [1.0]}, "plant.mass_kg.x", "cannot set inside 'mass_kg': it is a value"),
    # Inside ARC's optional section, absent while ARC is ARCNN minus its network: the schema's own
    # reason (was "controllers.arc.k1: expected a number, got None").
    ({"controllers.arc.k1": [100.0]}, "controllers.arc", "is ignored while arc_from_arcnn is true"),
    # A grid value is given, not drawn: an integer field refuses 2.6 (was silently rounded to 3).
    ({"plant.substeps": [1, 2.6]}, "plant.substeps", "expected an integer, got 2.6"),
])
def test_swept_keys_are_refused_with_the_reason(grid, key, words):
    spec = spec_of({"controllers": ["arc"], "cases": [1], "grid": grid})
    with pytest.raises(ConfigError) as e:
        sw.plan(spec)
    assert e.value.key_path == key and words in str(e.value), str(e.value)
    assert str(e.value).startswith("spec.yaml: ")


def test_samples_hold_the_values_the_runs_use(tmp_path):
    # YAML 1.1 reads 1.0e8 (no sign in the exponent) as a string; the schema takes it as the number.
    # The records (and so the sensitivity and the figure) must hold the number, not the string.
    path = tmp_path / "spec.yaml"
    path.write_text("controllers: [arc]\ncases: [1]\ngrid:\n  plant.bulk_modulus_pa: [1.0e8, 2.0e8, 4.0e8]\n"
                    "  plant.mass_kg: [40]\n")
    samples, jobs = sw.plan(sw.read_spec(path))
    assert [s["plant.bulk_modulus_pa"] for s in samples] == [1e8, 2e8, 4e8]
    assert all(type(s["plant.bulk_modulus_pa"]) is float and type(s["plant.mass_kg"]) is float for s in samples)
    assert [j.cfg.plant.bulk_modulus_pa for j in jobs] == [1e8, 2e8, 4e8]


def test_summary_median_and_failed_runs_by_hand():
    spec = spec_of({"controllers": ["pid"], "cases": [1], "bound": 2.5,
                    "grid": {"plant.mass_kg": [10.0, 20.0, 30.0, 40.0, 50.0]}})
    metric = [1.0, 2.0, 3.0, 4.0, math.nan]  # the last run a NaN: the worst, not a wild card
    recs = [{"run": i, "sample": i, "controller": "pid", "case": 1, "plant.mass_kg": 10.0 * (i + 1),
             "steady_max_error_m": m, "diverged": False, "passed": m <= 2.5} for i, m in enumerate(metric)]
    g = sw.summarize(spec, recs[:4])["groups"][0]
    assert g["median"] == 2.5  # the mean of the middle two (was 3.0, the upper one)
    assert g["worst"]["run"] == 3 and g["passed"] == 2
    g = sw.summarize(spec, recs)["groups"][0]
    assert g["worst"]["run"] == 4 and g["worst"]["steady_max_error_m"] == math.inf and g["median"] == 3.0
    assert g["sensitivity"]["plant.mass_kg"]["spearman"] == pytest.approx(1.0)
    head = sw.format_table(spec_of({"metric": "rms_error_m"}), []).split("\n")[0].split()
    assert len(head) == len(set(head))  # the metric's column once


FAILING = {  # the first run raises (see the monkeypatch below), the second is an ordinary one
    "controllers": ["pid"], "cases": [1], "transport": "direct",
    "fixed": {"sim.duration_s": 0.3, "sim.steady_start_s": 0.1},
    "bound": 1.0e-3, "grid": {"plant.mass_kg": [0.001, 40.0]},
}


def test_a_run_that_raises_is_a_failed_run_not_a_failed_sweep(tmp_path, capsys, monkeypatch):
    import runtime.sim.runs as runs

    plain = runs.simulate

    def simulate(cfg, *args, **kwargs):  # a defect that only some configurations reach
        if cfg.plant.mass_kg < 1.0:
            raise ValueError("cannot convert float NaN to integer")
        return plain(cfg, *args, **kwargs)

    monkeypatch.setattr(runs, "simulate", simulate)
    path = write_spec(tmp_path, FAILING)
    out_dir = tmp_path / "out"
    assert main(["sweep", str(path), "--json", "--jobs", "1", "--quiet", "--out", str(out_dir)]) == EXIT_OK
    cap = capsys.readouterr()

    def strict(text):  # JSON has no NaN or Infinity: jq and browsers refuse them
        return json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in the JSON"))

    doc = strict(cap.out)
    failed, ok = doc["runs"]
    assert failed["error"] and failed["diverged"] is True and failed["passed"] is False
    assert failed["steady_max_error_m"] is None and set(failed) == set(ok)  # the same columns
    assert ok["error"] is None and ok["passed"] is True and ok["steady_max_error_m"] > 0.0
    assert doc["summary"]["groups"][0]["worst"]["run"] == 0 and doc["summary"]["passed"] == 1
    assert cap.err.count("\n") == 1 and "1 run(s) failed with an error" in cap.err
    strict((out_dir / "runs.json").read_text())
    strict((out_dir / "summary.json").read_text())
    lines = (out_dir / "runs.csv").read_text().splitlines()
    assert len(lines) == 3 and lines[0].endswith(",error,passed")


def test_cli_checks_jobs_and_out_before_any_run(tmp_path, capsys):
    path = write_spec(tmp_path, SMALL)
    assert main(["sweep", str(path), "--jobs", "0", "--quiet"]) == EXIT_CONFIG
    assert "--jobs: 0; allowed at least 1" in capsys.readouterr().err
    (tmp_path / "a_file").write_text("")
    assert main(["sweep", str(path), "--jobs", "1", "--out", str(tmp_path / "a_file"), "--quiet"]) == EXIT_CONFIG
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.count("\n") == 1 and "--out: cannot write the results there" in cap.err


def test_cli_output_says_the_base_configuration(tmp_path, capsys):
    d = json.loads(json.dumps(SMALL))
    d.pop("monte_carlo")
    d["controllers"] = ["pid"]
    path = write_spec(tmp_path, d)
    assert main(["sweep", str(path), "--json", "--jobs", "1", "--quiet", "--set", "controllers.pid.kp=1.0"]) == EXIT_OK
    base = json.loads(capsys.readouterr().out)["base_config"]
    assert base["sets"] == ["controllers.pid.kp=1.0"] and base["path"].endswith("emulated-rig.yaml")


def _free_loopback_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("address, words", [
    ("foo", "not a scheduler address (missing port number"),
    ("tcp://127.0.0.1:notaport", "not a scheduler address"),
    ("ucx://127.0.0.1:5", "not a scheduler address (protocol 'ucx')"),
    (None, "connection refused"),  # a loopback port where nothing listens: at once, not after 10 s of retries
])
def test_cli_dask_address_errors_are_one_line(tmp_path, capsys, address, words, environment_restored):
    pytest.importorskip("distributed", reason="the 'dask' extra is not installed")
    address = address or f"tcp://127.0.0.1:{_free_loopback_port()}"
    assert main(["sweep", str(write_spec(tmp_path, SMALL)), "--dask", address, "--quiet"]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err and "Traceback" not in err, err


def test_dask_scheduler_without_workers_is_an_error_not_a_hang(monkeypatch, environment_restored):
    distributed = pytest.importorskip("distributed", reason="the 'dask' extra is not installed")
    monkeypatch.setattr(sw, "DASK_TIMEOUT_S", 1.0)
    with distributed.LocalCluster(n_workers=0, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        with pytest.raises(sw.EngineError, match="has no workers"):
            sw.sweep(spec_of(SMALL), dask=cluster.scheduler_address)


@pytest.mark.parametrize("signame, code, err", [
    ("SIGINT", 130, "arcnn-hil: interrupted"),  # Ctrl-C, or kill -INT: the runs are not awaited
    ("SIGTERM", -15, ""),  # the parent dies at once; its workers must not run on as orphans
])
def test_a_signal_ends_the_workers_at_once(tmp_path, signame, code, err):
    """A signal to the command alone: its exit, and the pool's workers gone, not left in their runs."""
    import os
    import signal
    import subprocess
    import sys
    import time

    d = json.loads(json.dumps(SMALL))
    d["fixed"] = {"sim.duration_s": 1500.0, "sim.steady_start_s": 1.0}  # a minute or more a run: never awaited
    path = write_spec(tmp_path, d)
    err_path = tmp_path / "stderr"  # a file, not a pipe: orphaned workers would hold a pipe open
    p = subprocess.Popen([sys.executable, "-m", "runtime.cli", "sweep", str(path), "--jobs", "2", "--quiet"],
                         stdout=subprocess.DEVNULL, stderr=err_path.open("w"), start_new_session=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))

    def children():
        try:
            with open(f"/proc/{p.pid}/task/{p.pid}/children") as fh:
                return [int(x) for x in fh.read().split()]
        except OSError:
            return []

    def alive(pid):
        try:
            with open(f"/proc/{pid}/stat") as fh:
                return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
        except OSError:
            return False

    workers = []
    with reaped(p, group=True):  # the session the test made: the command and whatever of its workers is left
        deadline = time.monotonic() + 30.0
        while len(children()) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        workers = children()
        assert len(workers) >= 2, "the pool did not start"
        time.sleep(0.5)  # the workers are inside their runs
        os.kill(p.pid, getattr(signal, signame))
        try:
            rc = p.wait(timeout=30.0)  # a hang guard: the runs take minutes
        except subprocess.TimeoutExpired:
            pytest.fail(f"the sweep waited for its running runs after {signame}")
        assert rc == code
        deadline = time.monotonic() + 10.0
        while any(alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not any(alive(w) for w in workers), f"workers left running after {signame}"
        assert err_path.read_text().strip() == err


def test_the_configuration_without_the_swept_values_need_not_be_valid():
    # 1 s runs with the file's steady_start_s of 10 s are invalid, but every sample sets its own
    # steady_start_s: the sweep is valid (it was refused: the base was built on its own first).
    spec = spec_of({"controllers": ["pid"], "cases": [1], "fixed": {"sim.duration_s": 1.0},
                    "grid": {"sim.steady_start_s": [0.2, 0.5]}})
    samples, jobs = sw.plan(spec)
    assert [j.cfg.sim.steady_start_s for j in jobs] == [0.2, 0.5]
    # A sample that is wrong says which; a fixed value that is wrong whatever the sample says so.
    with pytest.raises(ConfigError) as e:
        sw.plan(spec_of({"controllers": ["pid"], "cases": [1], "fixed": {"sim.duration_s": 1.0},
                         "grid": {"sim.steady_start_s": [0.2, 5.0]}}))
    assert "sample 1" in str(e.value) and e.value.key_path == "sim.steady_start_s"
    with pytest.raises(ConfigError) as e:
        sw.plan(spec_of({"controllers": ["pid"], "cases": [1], "fixed": {"sim.duration_s": -1.0},
                         "grid": {"plant.mass_kg": [40.0]}}))
    assert "sample" not in str(e.value) and e.value.key_path == "sim.duration_s"


def test_cli_set_of_a_swept_key_is_said_to_change_nothing(tmp_path, capsys):
    d = json.loads(json.dumps(SMALL))
    d["controllers"] = ["pid"]
    d["monte_carlo"]["samples"] = 1
    path = write_spec(tmp_path, d)
    assert main(["sweep", str(path), "--json", "--jobs", "1", "--quiet", "--set", "plant.mass_kg=45"]) == EXIT_OK
    cap = capsys.readouterr()
    assert json.loads(cap.out)["runs"][0]["plant.mass_kg"] != 45.0  # the documented order: the sample wins
    assert cap.err == ("arcnn-hil sweep: --set 'plant.mass_kg=45': the sweep sets plant.mass_kg in every run "
                       "(the sample wins)\n")


def test_jobs_with_dask_is_said_to_do_nothing(tmp_path, capsys, environment_restored):
    """`--jobs` means local worker processes: with `--dask` it was ignored without a word."""
    pytest.importorskip("distributed", reason="the 'dask' extra is not installed")
    address = f"tcp://127.0.0.1:{_free_loopback_port()}"  # nothing listens: refused at once
    assert main(["sweep", str(write_spec(tmp_path, SMALL)), "--dask", address, "--jobs", "3", "--quiet"]) \
        == EXIT_CONFIG
    err = capsys.readouterr().err
    assert "--jobs 3 does nothing with --dask" in err


@pytest.mark.parametrize("key, value, words", [
    ("controllers.pid.valve_limit_v", 0.0, "means no valve limit"),
    ("trajectory.velocity_limit_m_s", 1e-6, "the 'paper' reference reaches up to"),
])
def test_a_run_configuration_is_refused_where_sim_refuses_it(tmp_path, capsys, key, value, words):
    """The sweep built each run's configuration by the schema alone: what load_config checks of a
    whole configuration (a valve limit, the reference within its bounds) was skipped, and such runs ran."""
    d = json.loads(json.dumps(SMALL))
    d["fixed"] = {**d.get("fixed", {}), key: value}
    assert main(["sweep", str(write_spec(tmp_path, d)), "--quiet"]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert key in err and words in err and "Traceback" not in err, err
