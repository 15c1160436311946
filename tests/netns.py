"""Run commands concurrently inside ONE fresh, private network namespace (test helper).

Multi-process tests over ``udp_multicast`` must never send on the machine's
real interfaces.  :func:`run_in_netns` starts ``unshare -n`` (we run as
root), which gives a namespace whose only interface is ``lo``; inside it a
small launcher

1. runs the ``setup`` commands (default: bring ``lo`` up and route the IPv4
   multicast range ``224.0.0.0/4`` over it — without the route joining a
   group fails with ENODEV),
2. refuses to go on unless ``lo`` is the only interface (a guard against a
   namespace that is not private after all),
3. starts every command at once (optionally ``stagger_s`` apart), waits for
   all of them up to ``timeout_s`` and kills what is left,

and reports each command's return code and output, which come back as
``subprocess.CompletedProcess`` objects in the order given (``returncode``
-9 and a note in ``stderr`` for a command that was killed at the timeout).

Only IPv4 multicast works on ``lo`` there: the IPv6 default group of
python-can joins (with an ``ff00::/8`` route) but nothing is delivered.

Usage (the lead's two-process daemon test can reuse it)::

    ok, why = netns_available()
    if not ok:
        pytest.skip(why)
    rx, tx = run_in_netns([[sys.executable, "rx.py"], [sys.executable, "tx.py"]], timeout_s=20)
"""
from __future__ import annotations

import functools
import json
import os
import shutil
import subprocess
import sys
import textwrap
from collections.abc import Mapping, Sequence

DEFAULT_SETUP: tuple[tuple[str, ...], ...] = (
    ("ip", "link", "set", "lo", "up"),
    ("ip", "route", "add", "224.0.0.0/4", "dev", "lo"),
)

_LAUNCHER = r'''
import json, os, socket, subprocess, sys, tempfile, time
spec = json.loads(sys.argv[1])
for cmd in spec["setup"]:
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode:
        print(json.dumps({"error": f"setup {cmd} failed: {r.stderr.strip()}"}))
        sys.exit(0)
names = sorted(n for _, n in socket.if_nameindex())
if names != ["lo"]:
    print(json.dumps({"error": f"not a private namespace: interfaces {names}"}))
    sys.exit(0)
procs = []
for i, cmd in enumerate(spec["cmds"]):
    if i and spec["stagger_s"]:
        time.sleep(spec["stagger_s"])
    out = tempfile.TemporaryFile(mode="w+")
    err = tempfile.TemporaryFile(mode="w+")
    p = subprocess.Popen(cmd, stdout=out, stderr=err, stdin=subprocess.DEVNULL, text=True,
                         env=spec["env"], cwd=spec["cwd"])
    procs.append((p, out, err))
deadline = time.monotonic() + spec["timeout_s"]
results = []
for p, out, err in procs:
    killed = False
    try:
        p.wait(timeout=max(0.0, deadline - time.monotonic()))
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()
        killed = True
    out.seek(0); err.seek(0)
    e = err.read()
    if killed:
        e += f"\n[netns] killed after timeout {spec['timeout_s']} s\n"
    results.append({"returncode": -9 if killed else p.returncode, "stdout": out.read(), "stderr": e})
print(json.dumps({"results": results}))
'''


class NetnsError(RuntimeError):
    """The namespace could not be created or set up."""


def _run_launcher(spec: dict, timeout_s: float) -> dict:
    unshare = shutil.which("unshare")
    if unshare is None:
        raise NetnsError("unshare(1) not found")
    try:
        r = subprocess.run(
            [unshare, "-n", sys.executable, "-c", _LAUNCHER, json.dumps(spec)],
            capture_output=True, text=True, timeout=timeout_s + 15, stdin=subprocess.DEVNULL,
        )
    except subprocess.TimeoutExpired as exc:
        raise NetnsError(f"netns launcher hung past {timeout_s + 15} s") from exc
    if r.returncode:
        raise NetnsError(f"unshare -n failed (rc {r.returncode}): {r.stderr.strip()[-500:]}")
    try:
        report = json.loads(r.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError) as exc:
        raise NetnsError(f"netns launcher said nothing usable: {r.stdout[-500:]!r} {r.stderr[-500:]!r}") from exc
    if "error" in report:
        raise NetnsError(report["error"])
    return report


@functools.lru_cache(maxsize=None)
def netns_available(setup: tuple[tuple[str, ...], ...] = DEFAULT_SETUP) -> tuple[bool, str]:
    """``(True, "")`` if a private namespace with ``setup`` can be made here, else ``(False, reason)``."""
    if sys.platform != "linux":
        return False, f"network namespaces need Linux (this is {sys.platform})"
    for tool in ("unshare", "ip"):
        if shutil.which(tool) is None:
            return False, f"{tool} not found on PATH"
    try:
        _run_launcher({"setup": [list(c) for c in setup], "cmds": [], "timeout_s": 5.0,
                       "stagger_s": 0.0, "env": dict(os.environ), "cwd": None}, 5.0)
    except NetnsError as exc:
        return False, f"cannot create a private network namespace: {exc}"
    return True, ""


def run_in_netns(
    cmds: Sequence[Sequence[str]],
    timeout_s: float,
    *,
    setup: Sequence[Sequence[str]] = DEFAULT_SETUP,
    env: Mapping[str, str] | None = None,
    cwd: str | None = None,
    stagger_s: float = 0.0,
) -> list[subprocess.CompletedProcess]:
    """Start ``cmds`` concurrently in one new network namespace; wait up to ``timeout_s``.

    ``env`` defaults to this process's environment with the repository root
    prepended to ``PYTHONPATH`` (so children can ``import drivers``).
    Raises :class:`NetnsError` if the namespace cannot be made.
    """
    if env is None:
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        env = dict(os.environ)
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    spec = {
        "setup": [list(c) for c in setup],
        "cmds": [list(c) for c in cmds],
        "timeout_s": float(timeout_s),
        "stagger_s": float(stagger_s),
        "env": dict(env),
        "cwd": cwd,
    }
    report = _run_launcher(spec, timeout_s)
    return [
        subprocess.CompletedProcess(list(c), r["returncode"], r["stdout"], r["stderr"])
        for c, r in zip(cmds, report["results"])
    ]


def placement() -> tuple[list[str], list[str]]:
    """Command prefixes placing the plant and the controller as systemd/ deploys them.

    Plant SCHED_FIFO 70 on the first CPU, controller on the second (its own
    SCHED_FIFO 80 comes from runtime.rt.rtsetup), so the two loops do not
    compete for a CPU.  Where chrt/taskset or a second CPU are missing, the
    processes run unplaced.
    """
    import os
    import shutil

    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    if len(cpus) < 2 or not (shutil.which("taskset") and shutil.which("chrt")):
        return [], []
    try:
        ok = subprocess.run(["chrt", "-f", "70", "true"], capture_output=True, timeout=5).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        ok = False
    return (["taskset", "-c", str(cpus[0])] + (["chrt", "-f", "70"] if ok else []),
            ["taskset", "-c", str(cpus[1])])


#: The start of the process-kill orchestrators (tests/test_sigterm.py, tests/test_kill_matrix.py),
#: scripts that run inside the namespace: imports, and the helpers both use.
ORCHESTRATOR_HELPERS = textwrap.dedent("""
    import json, os, signal, subprocess, sys, time

    def wait_for(pred, timeout_s, step=0.005):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if pred():
                return True
            time.sleep(step)
        return pred()

    def frames_since(log_path, t0):
        \"\"\"The frames a listener logged (one JSON line each) at or after t0.\"\"\"
        out = []
        with open(log_path) as fh:
            for line in fh:
                if not line.endswith("\\n"):
                    break  # a line being written
                f = json.loads(line)
                if f["t"] >= t0:
                    out.append(f)
        return out

    def stop(p, timeout=5.0):
        \"\"\"SIGCONT (it may be stopped) and SIGTERM, SIGKILL after timeout; its return code.\"\"\"
        if p.poll() is None:
            p.send_signal(signal.SIGCONT)
            p.send_signal(signal.SIGTERM)
            try:
                return p.wait(timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
                return "killed after SIGTERM timeout"
        return p.returncode

""")
