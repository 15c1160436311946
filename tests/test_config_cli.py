"""Configuration validation and the command line: key paths, ranges, exit codes, JSON."""
import json
import subprocess
import sys

import pytest
import yaml

from runtime.app import EXIT_BUS, EXIT_CONFIG
from runtime.cli import main
from runtime.config.tree import load_config
from runtime.config.schema import ConfigError
from runtime.sim.report import JSON_KEYS

from conftest import CONFIGS


def write(tmp_path, data, name="c.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return p


def rig_data():
    return yaml.safe_load((CONFIGS / "emulated-rig.yaml").read_text())


@pytest.mark.parametrize("mutate, key_path, words", [
    (lambda d: d["plant"].update(supply_presure_pa=7e6), "plant.supply_presure_pa", "did you mean 'supply_pressure_pa'"),
    (lambda d: d["loop"].update(period_s=5.0), "loop.period_s", "allowed [1e-05, 1.0]"),
    (lambda d: d["controllers"]["arcnn"].update(k1=-1.0), "controllers.arcnn.k1", "allowed (0.0, 1000000.0)"),
    (lambda d: d["controllers"]["arcnn"]["network"].update(channel="both"), "controllers.arcnn.network.channel", "not one of"),
    (lambda d: d["sim"].update(steady_start_s=30.0), "sim.steady_start_s", "must be below duration_s"),
    (lambda d: d.update(layout={"can_ids": {"valve": 0x900}}), "layout.can_ids.valve", "11-bit"),
    (lambda d: d["controllers"]["arcnn"].update(theta_init=[900.0, 0.0, 0.0, 4e-12]), "controllers.arcnn.theta_init", "outside"),
    (lambda d: d["loop"].update(command_delay_cycles=0), "loop.command_delay_cycles", "use --direct" ),
    # λ Ts = 50: 1 - exp(-λ Ts) rounds to 1 and the estimator divided by 0 when built (ZeroDivisionError).
    (lambda d: d["controllers"]["arcnn"]["indirect"].update(filter_rad_s=5e4), "controllers.arcnn.indirect.filter_rad_s",
     "allowed (0, 3141.59) rad/s, below the Nyquist rate"),
    # Shorter than a period: forgetting factor 1 - 1e-3/1e-300 < 0, a zero pivot (ZeroDivisionError) in the step.
    (lambda d: d["controllers"]["arcnn"]["indirect"].update(memory_s=1e-300), "controllers.arcnn.indirect.memory_s",
     "allowed (0.001, 1e+06) s, longer than one loop period"),
    # 1000 periods of told latency, predicted over on every sample (30x the step's cost); the cycles key stops at 20.
    (lambda d: d["model"].update(sensor_latency_s=1.0), "model.sensor_latency_s", "allowed [0, 0.02] s, at most 20 periods"),
    # Rounds to a 0 ns sample clock: ZeroDivisionError building the emulator (a traceback from `run`).
    (lambda d: d.update(emulator={"free_period_s": 1e-300}), "emulator.free_period_s", "allowed 0 (the loop's period) or [1e-05, 1.0] s"),
    # Within its own range but above the told supply: math domain error (√ of Ps - Pr < 0) building the estimator.
    (lambda d: d["model"].update(return_pressure_pa=1e7), "model.return_pressure_pa", "must be below supply_pressure_pa"),
    # Positive, but b² underflows: ZeroDivisionError building the network.
    (lambda d: d["controllers"]["arcnn"]["network"].update(width=1e-200), "controllers.arcnn.network.width",
     "allowed [1e-06, 1000000.0]"),
])
def test_bad_values_name_their_key_path_and_range(tmp_path, mutate, key_path, words):
    d = rig_data()
    mutate(d)
    with pytest.raises(ConfigError) as info:
        load_config(write(tmp_path, d))
    assert info.value.key_path == key_path
    assert words in str(info.value) or (key_path == "loop.command_delay_cycles" and "direct" in str(info.value))


def test_shipped_configs_validate():
    for p in CONFIGS.glob("*.yaml"):
        if p.name == "frames.yaml":
            continue
        assert load_config(p).name


def test_cli_exits_2_before_touching_the_bus(tmp_path, capsys):
    d = rig_data()
    d["bus"] = {"interface": "virtual", "channel": "never-opened", "bitrate": -5}
    rc = main(["control", "--config", str(write(tmp_path, d)), "--duration-s", "0.1"])
    assert rc == EXIT_CONFIG
    assert "bus.bitrate" in capsys.readouterr().err


def test_cli_exits_3_when_the_bus_cannot_be_opened(tmp_path, caplog):
    d = rig_data()
    # socketcan on an interface no machine has: fails with or without AF_CAN.
    d["bus"] = {"interface": "socketcan", "channel": "arcnnnope0"}
    rc = main(["control", "--config", str(write(tmp_path, d)), "--duration-s", "0.1"])
    assert rc == EXIT_BUS
    assert "arcnnnope0" in caplog.text


def test_cli_refuses_a_bus_loop_without_delay(capsys):
    rc = main(["sim", "--config", str(CONFIGS / "paper.yaml"), "--bus", "--controller", "pid", "--case", "1"])
    assert rc == EXIT_CONFIG
    assert "--direct" in capsys.readouterr().err


def test_sim_json_is_stable_and_out_writes_records_and_figures(tmp_path):
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "runtime.cli", "sim", "--controller", "arcnn,pid", "--case", "3",
           "--duration-s", "2", "--json", "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    runs = json.loads(proc.stdout)
    assert [(r["controller"], r["case"]) for r in runs] == [("arcnn", 3), ("pid", 3)]
    for r in runs:
        assert tuple(r) == JSON_KEYS
        assert r["transport"] == "bus"
        assert isinstance(r["diverged"], bool)
    names = {p.name for p in out.iterdir()}
    assert {"arcnn_case3", "pid_case3", "summary.json", "report.html", "tracking_error_case3.png",
            "disturbance_case3.png", "estimates_case3.png", "command_case3.png"} <= names
    for run in ("arcnn_case3", "pid_case3"):  # one run record each (docs/records.md)
        assert {"config.yaml", "can.blf", "signals.npy.xz", "summary.json"} <= {p.name for p in (out / run).iterdir()}
    assert (out / "tracking_error_case3.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rep = subprocess.run([sys.executable, "-m", "runtime.cli", "report", str(out), "--json", "--no-figures"],
                         capture_output=True, text=True, timeout=60)
    assert rep.returncode == 0, rep.stderr
    assert json.loads(rep.stdout) == runs


def test_sim_rejects_unknown_controller(capsys):
    assert main(["sim", "--controller", "lqr"]) == EXIT_CONFIG
    assert "lqr" in capsys.readouterr().err


# --set and extends: through load_config, typed and validated like the file


def test_set_overrides_are_typed_and_validated_like_the_file():
    rig = CONFIGS / "emulated-rig.yaml"
    cfg = load_config(rig, sets=["plant.mass_kg=60", "controllers.arcnn.network.grid=[[-1, 0, 1], [-1, 1]]",
                                 "trajectory.kind=sines"])
    assert cfg.plant.mass_kg == 60.0 and isinstance(cfg.plant.mass_kg, float)
    assert cfg.controllers.arcnn.network.grid == ((-1.0, 0.0, 1.0), (-1.0, 1.0))
    assert cfg.trajectory.kind == "sines"
    assert cfg.controllers.arcnn.k1 == load_config(rig).controllers.arcnn.k1
    with pytest.raises(ConfigError) as info:
        load_config(rig, sets=["plant.mass_kg=-60"])
    assert info.value.key_path == "plant.mass_kg" and "allowed (0.0, 100000.0)" in str(info.value)
    with pytest.raises(ConfigError) as info:
        load_config(rig, sets=["controllers.arcnn.netwrk.width=1"])
    assert info.value.key_path == "controllers.arcnn.netwrk" and "did you mean 'network'" in str(info.value)


def test_an_overlay_is_the_base_plus_its_changes(tmp_path):
    overlay = tmp_path / "heavy.yaml"
    overlay.write_text(f"extends: {CONFIGS / 'emulated-rig.yaml'}\nname: heavy\nplant:\n  mass_kg: 60.0\n")
    base, cfg = load_config(CONFIGS / "emulated-rig.yaml"), load_config(overlay)
    assert cfg.name == "heavy" and cfg.plant.mass_kg == 60.0
    # Everything else is the base's, sections merged key by key.
    assert cfg.plant.valve_input_limit_v == base.plant.valve_input_limit_v == 10.0
    assert cfg.controllers == base.controllers and cfg.sim == base.sim
    assert cfg.source_path == str(overlay)


def test_cli_set_and_extends_errors_are_one_line_with_the_key_path(tmp_path, capsys):
    overlay = tmp_path / "o.yaml"
    overlay.write_text(f"extends: {CONFIGS / 'emulated-rig.yaml'}\n")
    assert main(["check-config", "--config", str(overlay), "--set", "plant.mass_kg=60",
                 "--set", "loop.period_s=2.0e-3"]) == 0
    assert "OK" in capsys.readouterr().out
    # Inside a value the file gives: refused by the reader; inside a default: by the schema.
    assert main(["check-config", "--config", str(overlay), "--set", "plant.valve_input_limit_v.x=1"]) == EXIT_CONFIG
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1
    assert "plant.valve_input_limit_v.x: cannot set inside plant.valve_input_limit_v: it is a number" in err[0]
    assert main(["check-config", "--config", str(overlay), "--set", "plant.mass_kg.x=1"]) == EXIT_CONFIG
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "plant.mass_kg: expected a number, got {'x': 1}" in err[0]
    assert main(["check-config", "--config", str(overlay), "--json", "--set", "plant.mass_kg=60"]) == 0
    assert json.loads(capsys.readouterr().out)["plant"]["mass_kg"] == 60.0


def test_config_error_survives_pickling():
    """A worker process's ConfigError reaches the parent whole (process pools pickle it)."""
    import pickle

    from runtime.errors import ConfigError

    err = ConfigError("plant.mass_kg", "must be in [1, 1e4], got 0")
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is ConfigError
    assert (back.key_path, back.message, str(back)) == (err.key_path, err.message, str(err))
