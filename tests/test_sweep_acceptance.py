"""`arcnn-hil sweep` from outside: specs, keys and output paths the first tests did not try."""
from __future__ import annotations

import json
import math

import pytest
import yaml

from runtime.app import EXIT_BUS, EXIT_CONFIG, EXIT_FAULT, EXIT_OK
from runtime.cli import main
from runtime.config.yamlsafe import ConfigFileError
from runtime.sim import sweep as sw

SHORT = {"sim.duration_s": 0.3, "sim.steady_start_s": 0.1}


def write_spec(tmp_path, data, name="spec.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


def one_line_error(capsys) -> str:
    cap = capsys.readouterr()
    assert cap.out == "" and "Traceback" not in cap.err and cap.err.count("\n") == 1, cap.err
    return cap.err


def tiny(**extra):
    return {"controllers": ["pid"], "cases": [1], "transport": "direct", "fixed": dict(SHORT), **extra}


# --- checked before any run, like `sim` checks them -------------------------------------


def test_bus_load_over_the_limit_is_refused_before_the_runs(tmp_path, capsys):
    # `sim --set bus.bitrate=125000` exits 3 (362 % load); the sweep ran it over the bus.
    spec = tiny(transport="bus", grid={"bus.bitrate": [1000000, 125000]})
    assert main(["sweep", str(write_spec(tmp_path, spec)), "--jobs", "1", "--quiet"]) == EXIT_BUS
    err = one_line_error(capsys)
    assert 'sample 1 {"bus.bitrate": 125000}' in err and "bus.bus_load_limit_pct" in err and "allowed" in err


def test_an_unreadable_frame_layout_is_refused_before_the_runs(tmp_path, capsys):
    # Every run failed in its worker ("cannot read frame mapping"), the sweep exited 0.
    spec = tiny(grid={"layout.frames_path": ["no-such-frames.yaml"]})
    assert main(["sweep", str(write_spec(tmp_path, spec)), "--jobs", "1", "--quiet"]) == EXIT_CONFIG
    err = one_line_error(capsys)
    assert "layout.frames_path" in err and "allowed" in err and "sample 0" in err


def test_the_layout_and_bus_check_runs_once_for_the_same_inputs(monkeypatch):
    import runtime.app as app

    calls = []
    plain = app.check_layout_and_bus
    monkeypatch.setattr(app, "check_layout_and_bus", lambda cfg, args=None: calls.append(cfg) or plain(cfg, args))
    spec = sw.parse_spec(tiny(transport="bus", grid={"plant.mass_kg": [30.0, 40.0, 50.0],
                                                     "bus.bitrate": [800000, 1000000]}), "s.yaml")
    samples, jobs = sw.plan(spec)
    assert len(samples) == 6 and len(calls) == 2  # one a bitrate, not one a sample


def test_a_swept_sim_transport_with_the_spec_transport_is_refused():
    # The records said sim.transport "bus" for runs the spec's transport: direct ran without a bus.
    with pytest.raises(ConfigFileError, match="sim.transport is also swept"):
        sw.parse_spec(tiny(grid={"sim.transport": ["bus", "direct"]}), "s.yaml")
    with pytest.raises(ConfigFileError, match="contradicts transport: direct"):
        sw.parse_spec(tiny(fixed={**SHORT, "sim.transport": "bus"}), "s.yaml")
    # Without the spec's transport each run takes its own.
    spec = sw.parse_spec({**tiny(grid={"sim.transport": ["bus", "direct"]}), "transport": None}, "s.yaml")
    _, jobs = sw.plan(spec)
    assert [j.transport for j in jobs] == ["bus", "direct"]


def test_source_path_is_not_a_value_to_sweep():
    spec = sw.parse_spec(tiny(grid={"source_path": ["/elsewhere/x.yaml"]}), "s.yaml")
    with pytest.raises(ConfigFileError, match="source_path: is the configuration file's path"):
        sw.plan(spec)


# --- draws that are no number ------------------------------------------------------------


def test_a_range_wider_than_a_float_is_refused():
    # uniform(-1e308, 1e308) drew inf; for an integer key, int(round(inf)) was an OverflowError traceback.
    with pytest.raises(ConfigFileError, match="wider than a float"):
        sw.parse_spec(tiny(monte_carlo={"samples": 2, "parameters": {
            "plant.substeps": {"distribution": "uniform", "low": -1.0e308, "high": 1.0e308}}}), "s.yaml")


def test_an_infinite_normal_draw_of_an_integer_key_is_a_config_error():
    def spec(seed):
        return sw.parse_spec(tiny(monte_carlo={"samples": 1, "seed": seed, "parameters": {
            "plant.substeps": {"distribution": "normal", "mean": 1.0, "std": 1.0e308}}}), "s.yaml")

    seed = next(s for s in range(1000) if math.isinf(sw.draw(spec(s))[0]["plant.substeps"]))
    with pytest.raises(ConfigFileError) as e:
        sw.plan(spec(seed))
    assert e.value.key_path == "plant.substeps" and "not finite" in str(e.value)


def test_an_error_names_a_huge_sample_in_a_short_line():
    huge = {"distribution": "log-uniform", "low": 1.0e300, "high": 1.0e301}  # integer keys: 301-digit draws
    keys = ("plant.substeps", "loop.command_delay_cycles", "emulator.max_sync_jump")
    spec = sw.parse_spec(tiny(monte_carlo={"samples": 1, "parameters": dict.fromkeys(keys, huge)}), "s.yaml")
    with pytest.raises(ConfigFileError) as e:
        sw.plan(spec)
    assert e.value.key_path in keys and "out of range; allowed" in str(e.value)
    assert len(str(e.value)) < 500  # was the whole sample, over 900 characters


# --- --out --------------------------------------------------------------------------------


def test_out_with_a_directory_where_a_file_goes_is_refused_before_the_runs(tmp_path, capsys, monkeypatch):
    ran = []
    monkeypatch.setattr(sw, "run_job", lambda job: ran.append(job) or (job.index, {}, 0.0))
    out = tmp_path / "out"
    (out / "runs.csv").mkdir(parents=True)  # was an IsADirectoryError traceback after every run
    path = write_spec(tmp_path, tiny())
    assert main(["sweep", str(path), "--jobs", "1", "--quiet", "--out", str(out)]) == EXIT_CONFIG
    assert "--out: cannot write the results there" in one_line_error(capsys) and not ran


def test_out_that_fails_while_writing_keeps_the_earlier_files(tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    out.mkdir()
    for name in sw.OUT_FILES:
        (out / name).write_text("earlier sweep")
    path = write_spec(tmp_path, tiny())

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(sw, "write_figure", full_disk)
    assert main(["sweep", str(path), "--jobs", "1", "--quiet", "--json", "--out", str(out)]) == EXIT_FAULT
    cap = capsys.readouterr()
    json.loads(cap.out)  # the results are on stdout
    assert "Traceback" not in cap.err and "No space left on device" in cap.err
    # No temporary left; the journal kept (--resume writes the files without running the runs again).
    assert sorted(p.name for p in out.iterdir()) == sorted([*sw.OUT_FILES, sw.JOURNAL_NAME])
    assert all((out / name).read_text() == "earlier sweep" for name in sw.OUT_FILES)  # none half-replaced
    assert "1 of 1 run(s) are kept" in cap.err


def test_out_replaces_the_files_of_an_earlier_sweep(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "runs.json").write_text("earlier sweep")
    path = write_spec(tmp_path, tiny(grid={"plant.mass_kg": [30.0, 40.0]}))
    assert main(["sweep", str(path), "--jobs", "1", "--quiet", "--out", str(out)]) == EXIT_OK
    capsys.readouterr()
    assert sorted(p.name for p in out.iterdir()) == ["runs.csv", "runs.json", "summary.json", "sweep.png"]
    runs = json.loads((out / "runs.json").read_text(), parse_constant=lambda c: pytest.fail(c))
    assert [r["plant.mass_kg"] for r in runs] == [30.0, 40.0]
    assert (out / "sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_out_is_written_although_stdout_is_closed_early(tmp_path, monkeypatch):
    # `sweep SPEC --json --out DIR | head -1` with 200 runs: DIR stayed empty, exit 0.
    class ClosedPipe:
        def write(self, text):
            raise BrokenPipeError(32, "Broken pipe")

        def flush(self):
            raise BrokenPipeError(32, "Broken pipe")

    out = tmp_path / "out"
    path = write_spec(tmp_path, tiny(grid={"plant.mass_kg": [30.0, 40.0]}))
    monkeypatch.setattr("sys.stdout", ClosedPipe())
    assert main(["sweep", str(path), "--jobs", "1", "--quiet", "--json", "--out", str(out)]) == EXIT_OK
    runs = json.loads((out / "runs.json").read_text())
    assert [r["plant.mass_kg"] for r in runs] == [30.0, 40.0]


@pytest.mark.parametrize("values, bad", [
    ([1, 2, 3, 2.0], "2.0"),  # a float for an integer key
    ([1, 2, "three"], "'three'"),
    ([1, 2, True], "True"),
    ([1, 2, 5000], "5000"),  # out of range
])
def test_every_choice_value_is_checked_drawn_or_not(values, bad):
    # With a seed that never drew the bad value the sweep ran; with another it was refused.
    def spec(seed):
        return sw.parse_spec(tiny(monte_carlo={"samples": 2, "seed": seed, "parameters": {
            "plant.substeps": {"distribution": "choice", "values": values}}}), "s.yaml")

    # A seed whose draws never pick the bad value (the draws hold the spec's own objects).
    seed = next(s for s in range(1000) if all(x["plant.substeps"] is not values[-1] for x in sw.draw(spec(s))))
    with pytest.raises(ConfigFileError) as e:
        sw.plan(spec(seed))
    assert e.value.key_path == "plant.substeps"
    assert f"monte_carlo.parameters.plant.substeps.values[{len(values) - 1}] {bad}" in str(e.value)


def test_a_choice_of_valid_mixed_values_runs_as_converted():
    # '50' and 40 for a float key: the schema's numbers, and the records say so.
    spec = sw.parse_spec(tiny(monte_carlo={"samples": 6, "seed": 3, "parameters": {
        "plant.mass_kg": {"distribution": "choice", "values": [40, 45.5, "50"]},
        "plant.spool_order": {"distribution": "choice", "values": ["first"]}}}), "s.yaml")
    samples, jobs = sw.plan(spec)
    assert {s["plant.mass_kg"] for s in samples} <= {40.0, 45.5, 50.0}
    assert all(isinstance(s["plant.mass_kg"], float) for s in samples)
    assert {s["plant.spool_order"] for s in samples} == {"first"} and len(jobs) == 6


def test_ctrl_c_mid_sweep_keeps_the_journal_and_leaves_an_earlier_out_whole(tmp_path, capsys, monkeypatch):
    # docs/sweep.md: exit 130, nothing on stdout, the four files of --out not written (an earlier sweep's
    # files whole); the runs done are kept in the journal beside them, for --resume.
    out = tmp_path / "out"
    out.mkdir()
    for name in ("runs.csv", "runs.json", "summary.json", "sweep.png"):
        (out / name).write_text("earlier sweep")
    plain, seen = sw.run_job, []

    def run_job(job):
        if seen:
            raise KeyboardInterrupt  # Ctrl-C during the second run
        seen.append(job)
        return plain(job)

    monkeypatch.setattr(sw, "run_job", run_job)
    path = write_spec(tmp_path, tiny(grid={"plant.mass_kg": [30.0, 40.0, 50.0]}))
    assert main(["sweep", str(path), "--jobs", "1", "--json", "--out", str(out)]) == 130
    cap = capsys.readouterr()
    assert cap.out == "" and len(seen) == 1
    assert cap.err.splitlines() == [
        f"arcnn-hil sweep: 1 of 3 run(s) are kept in {out / sw.JOURNAL_NAME}; resume with: "
        f"arcnn-hil sweep {path} --out {out} --jobs 1 --resume", "arcnn-hil: interrupted"]
    assert sorted(p.name for p in out.iterdir()) == sorted(["runs.csv", "runs.json", "summary.json", "sweep.png",
                                                            sw.JOURNAL_NAME])
    assert all((out / name).read_text() == "earlier sweep" for name in sw.OUT_FILES)
    assert [json.loads(line).get("run") for line in (out / sw.JOURNAL_NAME).read_text().splitlines()] == [None, 0]


def test_a_long_validation_has_its_own_progress_bar(monkeypatch, capsys):
    # 100 000 runs are allowed and took about 2 minutes of validation without a sign of life.
    monkeypatch.setattr(sw, "PLAN_PROGRESS_SAMPLES", 3)
    spec = sw.parse_spec(tiny(grid={"plant.mass_kg": [30.0, 40.0, 50.0]}), "s.yaml")
    samples, jobs = sw.plan(spec, progress=True)
    err = capsys.readouterr().err
    assert "3/3 configurations checked" in err and err.endswith("\n") and len(jobs) == 3
    sw.plan(sw.parse_spec(tiny(grid={"plant.mass_kg": [30.0, 40.0]}), "s.yaml"), progress=True)
    assert capsys.readouterr().err == ""  # a short validation: no bar


def test_the_error_names_the_bad_value_not_a_swept_one_the_sample_overrides(tmp_path, capsys):
    # --set plant.mass_kg=-1 (swept: the sample's 40 wins) and a bad plant.bulk_modulus_pa: the error
    # named plant.mass_kg -1, a value no run uses.
    path = write_spec(tmp_path, tiny(grid={"plant.mass_kg": [40.0]}))
    assert main(["sweep", str(path), "--jobs", "1", "--quiet", "--set", "plant.mass_kg=-1",
                 "--set", "plant.bulk_modulus_pa=-1"]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert "plant.bulk_modulus_pa: -1.0 is out of range" in err and "mass_kg: -1" not in err
    # The base alone wrong (no swept key involved) is still said without a sample.
    assert main(["sweep", str(path), "--jobs", "1", "--quiet", "--set", "plant.bulk_modulus_pa=-1"]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert err.startswith("arcnn-hil: configuration error: plant.bulk_modulus_pa: -1.0 is out of range")


def test_the_choice_check_builds_each_undrawn_value_once(monkeypatch):
    calls = []
    plain = sw.build
    monkeypatch.setattr(sw, "build", lambda cls, data: calls.append(1) or plain(cls, data))
    values = [1, 2] * 50  # 100 values, 2 distinct
    spec = sw.parse_spec(tiny(monte_carlo={"samples": 3, "parameters": {
        "plant.substeps": {"distribution": "choice", "values": values}}}), "s.yaml")
    samples, _ = sw.plan(spec)
    assert len(samples) == 3 and len(calls) <= 3 + 2  # the samples, then at most one a distinct value


def test_a_value_drawn_for_one_choice_is_still_checked_for_another():
    # 500 is drawn (and valid) for plant.substeps; for emulator.case ([1, 4]) it is not valid.
    def spec(seed):
        return sw.parse_spec(tiny(monte_carlo={"samples": 1, "seed": seed, "parameters": {
            "plant.substeps": {"distribution": "choice", "values": [500]},
            "emulator.case": {"distribution": "choice", "values": [1, 500]}}}), "s.yaml")

    seed = next(s for s in range(1000) if sw.draw(spec(s))[0]["emulator.case"] == 1)
    with pytest.raises(ConfigFileError) as e:
        sw.plan(spec(seed))
    assert e.value.key_path == "emulator.case" and "values[1] 500" in str(e.value)
