"""Shared by benchmarks/bench_rt.py: configs, CPU placement, and the in-namespace orchestrator.

Run as a script (``python benchmarks/_rt_common.py SPEC_JSON``) it is the
orchestrator that tests/netns.py starts inside a private network namespace:
it starts the plant emulator, then the controller with ``--duration-s``, waits
for the controller, stops the plant with SIGTERM and prints one JSON line
``{"plant": {...}, "control": {...}}`` with each one's return code, stdout and
stderr.  Never run it outside a namespace: the link is udp_multicast.
"""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
GROUP = "239.74.163.2"  # IPv4 group (the IPv6 default of python-can does not deliver on lo)


def rig_config(period_s: float = 1e-3, **sections) -> dict:
    """configs/emulated-rig.yaml as a dict, bus on udp_multicast, sections updated from ``sections``."""
    import yaml

    sys.path.insert(0, str(REPO))
    from runtime.config.tree import DEFAULT_CONFIG

    with open(DEFAULT_CONFIG, encoding="utf-8") as fh:
        data = yaml.safe_load(fh)
    data["bus"] = {"interface": "udp_multicast", "channel": GROUP}
    data.setdefault("loop", {})["period_s"] = period_s
    for name, values in sections.items():
        data.setdefault(name, {}).update(values)
    return data


def write_yaml(data: dict, path: Path) -> str:
    import yaml

    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


def placement() -> tuple[list[str], list[str]]:
    """Plant and controller placement as systemd/ deploys them (tests/netns.py)."""
    sys.path.insert(0, str(REPO / "tests"))
    from netns import placement as _placement

    return _placement()


def cli() -> list[str]:
    return [sys.executable, "-m", "runtime.cli"]


def orchestrate(spec: dict) -> dict:
    """Inside the namespace: plant, then control until its --duration-s ends, then stop the plant."""
    files = {name: (tempfile.TemporaryFile(mode="w+"), tempfile.TemporaryFile(mode="w+"))
             for name in ("plant", "control")}
    kw = dict(stdin=subprocess.DEVNULL, text=True, cwd=spec.get("cwd"))
    plant = subprocess.Popen(spec["plant"], stdout=files["plant"][0], stderr=files["plant"][1], **kw)
    time.sleep(spec.get("plant_head_start_s", 0.5))
    control = subprocess.Popen(spec["control"], stdout=files["control"][0], stderr=files["control"][1], **kw)
    try:
        control.wait(spec["timeout_s"])
    except subprocess.TimeoutExpired:
        control.kill()
        control.wait()
    if plant.poll() is None:
        plant.send_signal(signal.SIGTERM)
        try:
            plant.wait(10)
        except subprocess.TimeoutExpired:
            plant.kill()
            plant.wait()
    out = {}
    for name, p in (("plant", plant), ("control", control)):
        o, e = files[name]
        o.seek(0)
        e.seek(0)
        out[name] = {"returncode": p.returncode, "stdout": o.read(), "stderr": e.read()}
    return out


def run_pair(plant_cmd: list[str], control_cmd: list[str], timeout_s: float) -> dict:
    """Start the orchestrator in a fresh private network namespace (tests/netns.py)."""
    sys.path.insert(0, str(REPO / "tests"))
    from netns import run_in_netns

    spec = {"plant": plant_cmd, "control": control_cmd, "timeout_s": timeout_s, "cwd": str(REPO)}
    r, = run_in_netns([[sys.executable, str(Path(__file__).resolve()), json.dumps(spec)]],
                      timeout_s=timeout_s + 30, cwd=str(REPO))
    if r.returncode != 0:
        raise RuntimeError(f"orchestrator failed (rc {r.returncode}): {r.stderr[-3000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


if __name__ == "__main__":
    print(json.dumps(orchestrate(json.loads(sys.argv[1]))))
