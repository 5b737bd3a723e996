"""The loop-timing and bus benchmarks run (once, tiny) and write every row they promise.

Benchmarks are not tests: nothing here is timed and no figure is compared with a bar. Each
bench runs as a real child process (``--quick``: 0.5 s per row, one rate), in a folder of
its own (``TMPDIR`` and ``XDG_RUNTIME_DIR``, so sockets, ptys' files and the announced bus
stay out of other work's way); its bus servers take free ports. The child is reaped by the
``children`` fixture whatever happens, and SIGTERM makes the bench reap its own children on
the way out; at the end no process started from the test's folder may be left.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from rig_common import no_leftovers  # noqa: F401  (autouse: no thread or child left)

from firmware_py.core.processes import die_with_parent
from firmware_py.daemon.safety import SafetyState
from tools.bench.bench_loop import CYCLICTEST_MISSING

pytestmark = [pytest.mark.subprocess, pytest.mark.realtime, pytest.mark.slow]

STATES = {s.value for s in SafetyState}
FIGURES = ("median_us", "p99_us", "p999_us", "max_us", "overrun_pct")


def _run_bench(module: str, folder: Path, children: list[subprocess.Popen[bytes]],
               timeout_s: float) -> dict[str, Any]:
    out = folder / "out"
    env = {**os.environ, "TMPDIR": str(folder), "XDG_RUNTIME_DIR": str(folder)}
    log = folder / f"{module}.log"
    with open(log, "wb") as f:
        proc = subprocess.Popen([sys.executable, "-m", f"tools.bench.{module}",
                                 "--quick", "--out", str(out)], stdout=f,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                preexec_fn=die_with_parent())
    children.append(proc)
    try:
        rc = proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{module} --quick did not finish in {timeout_s} s:\n{log.read_text()}")
    assert rc == 0, log.read_text()
    name = "loop.json" if module == "bench_loop" else "bus.json"
    return json.loads((out / name).read_text())


def _left_from(folder: Path) -> list[str]:
    """Command lines of live processes that name ``folder`` (what the bench started)."""
    left = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if str(folder) in cmd:
            left.append(f"{pid}: {cmd}")
    return left


def _check_daemon_row(r: dict[str, Any]) -> None:
    assert r["ok"], r.get("error")
    assert r["state"] in STATES and r["why"], r
    if r["state"] == "SAFE_STOP":  # reported with its fault
        assert r["fault"] is not None and r["fault"]["message"] in r["why"]
    assert r["came_up"] and r["cycles"] > 0 and r["samples"] > 0
    assert all(k in r for k in FIGURES)
    assert r["fifo_granted"] in (True, False)


@pytest.mark.timeout(240)
def test_loop_bench_writes_every_row(short_dir: Path,
                                     children: list[subprocess.Popen[bytes]]) -> None:
    doc = _run_bench("bench_loop", short_dir, children, 200.0)
    assert doc["machine"]["cores"] >= 1 and doc["machine"]["kernel"]
    assert isinstance(doc["machine"]["sched_fifo_granted"], bool)
    rows = doc["rows"]
    assert doc["rates_hz"] == [500.0]
    keys = [(r["kind"], r["backend"], r["sched"]) for r in rows]
    want = [(kind, backend, sched) for sched in ("normal", "fifo")
            for kind, backend in (("cyclictest", "-"), ("send_periodic", "virtual"),
                                  ("daemon", "inprocess"), ("daemon", "can"),
                                  ("daemon", "serial"))]
    assert keys == want
    for r in rows:
        assert r["rate_hz"] == 500.0
        if r["kind"] == "daemon":
            _check_daemon_row(r)
        elif r["kind"] == "cyclictest" and not r["ok"]:
            assert r["error"] == CYCLICTEST_MISSING or "cyclictest exited" in r["error"]
        else:
            assert r["ok"], r.get("error")
            assert all(k in r for k in FIGURES) and r["samples"] > 0
    can = [r for r in rows if r["backend"] == "can"]
    # each bus server on a port of its own (picked free), on loopback only
    assert all(re.fullmatch(r"ws://127\.0\.0\.1:\d+/", r["link"]) for r in can), can
    assert all(r["frames_tx"] > 0 and r["frame_bits"] > 0 for r in can)
    assert all(r["bytes_tx"] > 0 for r in rows if r["backend"] == "serial")
    assert not _left_from(short_dir)


@pytest.mark.timeout(240)
def test_bus_bench_writes_every_row(short_dir: Path,
                                    children: list[subprocess.Popen[bytes]]) -> None:
    doc = _run_bench("bench_bus", short_dir, children, 200.0)
    rt = {r["backend"]: r for r in doc["round_trip"]}
    assert set(rt) == {"inprocess", "can", "serial"}
    for r in rt.values():
        assert r["ok"], r.get("error")
        assert r["n"] > 0 and r["median_us"] is not None and r["limit"]
    assert set(rt["can"]["wire_us"]) == {"500 kbit/s", "1000 kbit/s"}
    load = {(r["backend"], r["rate_hz"]): r for r in doc["load"]}
    assert set(load) == {("can", 500.0), ("serial", 500.0)}
    for r in load.values():
        assert r["ok"], r.get("error")
        assert r["state"] in STATES and r["why"]
    assert load[("can", 500.0)]["bits_per_cycle"] > 0
    assert set(load[("can", 500.0)]["load_pct"]) == {"500 kbit/s", "1000 kbit/s"}
    assert load[("serial", 500.0)]["bytes_tx_per_cycle"] > 0
    mr = {r["backend"]: r for r in doc["max_rate"]}
    assert set(mr) == {"inprocess", "can", "serial"}
    for r in mr.values():
        assert r["trials"] and all(t["state"] in STATES | {"no result"} and t["why"]
                                   for t in r["trials"])
    assert not _left_from(short_dir)
