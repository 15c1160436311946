"""The systemd units: static content checks, ``systemd-analyze verify`` and ``security``.

``verify`` needs every ``ExecStart=`` binary to exist.  ``/usr/local/bin/arcnn-hil``
exists on an installed rig, not in a checkout, so the units are verified from a
temporary copy in which that one path is replaced by an existing executable;
a separate test checks that, on the unmodified unit, the missing binary is the
*only* complaint — so the substitution hides nothing else.

``security --offline=yes`` appeared in systemd 250; older versions are skipped
with the reason.  No test needs a running systemd (PID 1 here is not).
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

UNIT_DIR = Path(__file__).resolve().parent.parent / "systemd"
BINARY = "/usr/local/bin/arcnn-hil"
ANALYZE = shutil.which("systemd-analyze") or ("/usr/bin/systemd-analyze" if os.path.exists("/usr/bin/systemd-analyze") else None)

UNITS = {
    # template file -> instance to analyse
    "arcnn-hil-controller@.service": "arcnn-hil-controller@rig1.service",
    "arcnn-hil-plant@.service": "arcnn-hil-plant@emu1.service",
    "arcnn-hil-vcan@.service": "arcnn-hil-vcan@vcan0.service",
}
MAX_EXPOSURE = {
    "arcnn-hil-controller@.service": 2.0,  # the requirement
    "arcnn-hil-plant@.service": 2.0,
    "arcnn-hil-vcan@.service": 2.0,
}


def parse_unit(path: Path) -> list[tuple[str, str, str]]:
    """``(section, key, value)`` triples; repeated keys are kept (configparser would not)."""
    out, section = [], ""
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and line.endswith("]"):
            section = line[1:-1]
            continue
        key, _, value = line.partition("=")
        out.append((section, key.strip(), value.strip()))
    return out


def values(path: Path, key: str, section: str = "Service") -> list[str]:
    return [v for s, k, v in parse_unit(path) if s == section and k == key]


def one(path: Path, key: str, section: str = "Service") -> str:
    vs = values(path, key, section)
    assert len(vs) == 1, f"{path.name}: {key}= set {len(vs)} times"
    return vs[0]


def systemd_version() -> int | None:
    if ANALYZE is None:
        return None
    out = subprocess.run([ANALYZE, "--version"], capture_output=True, text=True, timeout=30).stdout
    m = re.match(r"systemd (\d+)", out)
    return int(m.group(1)) if m else None


VERSION = systemd_version()
needs_analyze = pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze is not installed")


def staged_copy(tmp_path: Path) -> Path:
    """Copy the units, pointing ExecStart at an existing executable if the real one is missing."""
    d = tmp_path / "units"
    d.mkdir()
    stand_in = BINARY if os.access(BINARY, os.X_OK) else shutil.which("true") or "/bin/true"
    for f in UNIT_DIR.glob("*.service"):
        (d / f.name).write_text(f.read_text().replace(BINARY, stand_in))
    return d


def analyze(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ, SYSTEMD_LOG_COLOR="0", SYSTEMD_COLORS="0", SYSTEMD_PAGER="", LC_ALL="C.UTF-8")
    return subprocess.run([ANALYZE, *args], capture_output=True, text=True, timeout=120, cwd=cwd, env=env)


# --------------------------------------------------------------------------- static content
CONTROLLER = UNIT_DIR / "arcnn-hil-controller@.service"


def test_controller_unit_contract():
    u = CONTROLLER
    assert one(u, "Type") == "notify" and one(u, "NotifyAccess") == "main"
    assert one(u, "WatchdogSec") == "2s" and one(u, "Restart") == "on-failure" and one(u, "RestartSec")
    assert one(u, "ExecStart") == f"{BINARY} control --config /etc/arcnn-hil/%i.yaml"
    assert (one(u, "CPUSchedulingPolicy"), one(u, "CPUSchedulingPriority"), one(u, "CPUAffinity")) == ("fifo", "80", "1")
    assert one(u, "LimitMEMLOCK") == "infinity" and one(u, "LimitRTPRIO") == "99"
    assert one(u, "RestrictRealtime") == "no"  # it needs real time
    assert one(u, "User") == "arcnn-hil"
    assert set(one(u, "RestrictAddressFamilies").split()) == {"AF_CAN", "AF_UNIX", "AF_NETLINK"}
    assert one(u, "CapabilityBoundingSet") == ""  # the rlimits replace CAP_SYS_NICE / CAP_IPC_LOCK
    for key, value in [("NoNewPrivileges", "yes"), ("ProtectSystem", "strict"), ("PrivateDevices", "yes"),
                       ("MemoryDenyWriteExecute", "yes"), ("SystemCallArchitectures", "native"),
                       ("UMask", "0077"), ("IPAddressDeny", "any"), ("DevicePolicy", "closed"),
                       ("ProtectProc", "invisible"), ("KeyringMode", "private")]:
        assert one(u, key) == value, key


@pytest.mark.parametrize("name", sorted(UNITS))
def test_syscall_filter_keeps_what_the_loop_needs(name):
    filters = values(UNIT_DIR / name, "SystemCallFilter")
    assert "@system-service" in filters
    denied = {g for f in filters if f.startswith("~") for g in f[1:].split()}
    if name != "arcnn-hil-vcan@.service":
        # sched_setscheduler/sched_setaffinity live in @resources, mlockall in @memlock
        assert not denied & {"@resources", "@memlock", "sched_setscheduler", "mlockall"}


def test_networkd_vcan_files():
    netdev = parse_unit(UNIT_DIR / "80-vcan0.netdev")
    network = parse_unit(UNIT_DIR / "80-vcan0.network")
    assert ("NetDev", "Kind", "vcan") in netdev and ("NetDev", "Name", "vcan0") in netdev
    assert ("Match", "Name", "vcan0") in network


def test_vcan_unit_commands():
    starts = values(UNIT_DIR / "arcnn-hil-vcan@.service", "ExecStart")
    assert starts == ["-ip link add dev %i type vcan", "ip link set up %i"]


def test_the_install_instructions_name_configs_that_exist():
    """Was: systemd/README installed configs/rig1.yaml and configs/emu1.yaml, which do not exist."""
    root = UNIT_DIR.parent
    named = set()
    for doc in (UNIT_DIR / "README.md", root / "README.md", *UNIT_DIR.glob("*.service")):
        named |= set(re.findall(r"\bconfigs/[\w.-]+\.yaml\b", doc.read_text()))
    assert "configs/rig.yaml" in named
    missing = sorted(n for n in named if not (root / n).is_file())
    assert not missing, f"documented but not shipped: {missing}"


def test_the_rig_template_is_what_the_controller_unit_runs():
    """The unit runs `control --config /etc/arcnn-hil/%i.yaml`; the template passes every check for it."""
    from runtime.app import check_for_command, check_layout_and_bus
    from runtime.config.tree import load_config

    import argparse

    cfg = load_config(UNIT_DIR.parent / "configs" / "rig.yaml")
    args = argparse.Namespace(command="control", controller="arcnn", config=None)
    check_for_command(cfg, args)
    assert check_layout_and_bus(cfg, args)[1] <= cfg.bus.bus_load_limit_pct
    assert cfg.bus.interface == "socketcan"  # RestrictAddressFamilies=AF_CAN ... (no IP)


# --------------------------------------------------------------------------- systemd-analyze
@needs_analyze
@pytest.mark.parametrize("template", sorted(UNITS))
def test_verify_clean(template, tmp_path):
    d = staged_copy(tmp_path)
    r = analyze("verify", "--man=no", str(d / UNITS[template]), cwd=d)
    problems = [line for line in r.stderr.splitlines() if line.strip()]
    assert r.returncode == 0 and not problems, f"systemd-analyze verify:\n{r.stderr}"


@needs_analyze
def test_verify_unmodified_controller_only_misses_the_binary(tmp_path):
    if os.access(BINARY, os.X_OK):
        pytest.skip(f"{BINARY} is installed; test_verify_clean covers the unmodified unit")
    d = tmp_path / "orig"
    d.mkdir()
    shutil.copy(CONTROLLER, d / CONTROLLER.name)
    r = analyze("verify", "--man=no", str(d / UNITS[CONTROLLER.name]), cwd=d)
    problems = [line for line in r.stderr.splitlines() if line.strip()]
    assert problems and all(f"Command {BINARY} is not executable" in line for line in problems), r.stderr


def exposure(unit_path: Path, cwd: Path) -> float:
    r = analyze("security", "--offline=yes", "--no-pager", str(unit_path), cwd=cwd)
    if r.returncode != 0 and re.search(r"unrecognized option|unknown option", r.stderr):
        pytest.skip(f"systemd-analyze {VERSION} does not support security --offline: {r.stderr.strip()}")
    m = re.search(r"Overall exposure level for \S+: (\d+(?:\.\d+)?)", r.stdout)
    assert m, f"no exposure figure in systemd-analyze output:\n{r.stdout}\n{r.stderr}"
    return float(m.group(1))


@needs_analyze
@pytest.mark.skipif(VERSION is not None and VERSION < 250,
                    reason=f"systemd-analyze security --offline needs systemd >= 250, found {VERSION}")
@pytest.mark.parametrize("template", sorted(UNITS))
def test_security_exposure(template, tmp_path):
    d = staged_copy(tmp_path)
    level = exposure(d / UNITS[template], d)
    assert level <= MAX_EXPOSURE[template], f"{template}: exposure {level} > {MAX_EXPOSURE[template]}"


@pytest.mark.skipif(shutil.which("systemd-sysusers") is None, reason="systemd-sysusers is not installed")
def test_sysusers_file(tmp_path):
    conf = UNIT_DIR / "arcnn-hil.sysusers.conf"
    r = subprocess.run(["systemd-sysusers", "--dry-run", f"--root={tmp_path}", str(conf)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "Creating user 'arcnn-hil'" in r.stdout + r.stderr
