"""Tests of the crash-safe checkpoint store and the ``rbfbot weights`` commands."""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import os
import random
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from firmware_py.cli.weights import add_weights_subparser, run_weights
from firmware_py.persistence import checkpoint_store as cs
from firmware_py.persistence import weights_file as wf
from firmware_py.persistence.checkpoint_store import CheckpointStore, generation_of, inspect_file
from firmware_py.persistence.health import Health, HealthPolicy
from firmware_py.persistence.weights_file import NetworkShape, RbfWeights

CENTRES = np.linspace(-1.0, 1.0, 12).reshape(6, 2)
WIDTHS = np.array([0.5, 0.75])
FP = "fingerprint-of-robot-and-controller"


def network(fingerprint: str = FP, centres: np.ndarray = CENTRES) -> NetworkShape:
    """The controller's network: 6 units x 2 inputs -> 2 outputs."""
    return NetworkShape(
        centres=tuple(tuple(row) for row in centres.tolist()),
        widths=tuple(WIDTHS.tolist()),
        n_outputs=2,
        fingerprint=fingerprint,
    )


#: The network every generation saved by ``make_weights()`` fits (same fingerprint too).
SHAPE = network()


def make_weights(seed: int, fingerprint: str = FP, outputs: int = 2) -> RbfWeights:
    rng = np.random.default_rng(seed)
    return RbfWeights.create(
        rng.normal(size=(6, outputs)),
        CENTRES,
        WIDTHS,
        fingerprint,
        update_count=seed,
        meta={"scenario": "test"},
    )


def names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.is_file())


def corrupt_checksum(path: Path) -> None:
    """Change one weight's value, keeping valid JSON (so only the checksum catches it)."""
    doc = json.loads(path.read_text("utf-8"))
    doc["weights"][0][0] += 1.0
    path.write_text(json.dumps(doc), "utf-8")


# --------------------------------------------------------------------------- saving


def test_generations_increase_and_saved_time_is_stamped(tmp_path: Path) -> None:
    store = CheckpointStore(tmp_path / "ckpt", keep=10)
    before = time.time()
    paths = [store.save(make_weights(i)) for i in range(1, 5)]
    assert [p.name for p in paths] == [f"weights-{g:08d}.json" for g in range(1, 5)]
    assert [g for g, _ in store.generations()] == [1, 2, 3, 4]
    loaded = wf.load(paths[-1])
    assert loaded.saved_unix_s >= before
    assert loaded.weights.tobytes() == make_weights(4).weights.tobytes()
    # A fresh store object continues the numbering.
    assert CheckpointStore(tmp_path / "ckpt").save(make_weights(5)).name == "weights-00000005.json"


def test_keep_k_pruning(tmp_path: Path) -> None:
    store = CheckpointStore(tmp_path, keep=3)
    for i in range(1, 8):
        store.save(make_weights(i))
        assert len(store.generations()) == min(i, 3)
    assert [g for g, _ in store.generations()] == [5, 6, 7]
    with pytest.raises(ValueError):
        CheckpointStore(tmp_path, keep=0)


def test_pruning_never_deletes_rejected_files_and_moves_old_damage_aside(tmp_path: Path) -> None:
    store = CheckpointStore(tmp_path, keep=2)
    for i in range(1, 4):
        store.save(make_weights(i))
    old = store.path_for(2)
    corrupt_checksum(old)
    damaged = old.read_bytes()
    result = store.load_newest(SHAPE)
    assert result is not None and result[1].name == "weights-00000003.json"
    for i in range(4, 10):
        store.save(make_weights(i))
    assert [g for g, _ in store.generations()] == [8, 9]
    rejected = list(store.rejected_dir.iterdir())
    assert len(rejected) == 1 and rejected[0].read_bytes() == damaged
    assert rejected[0].name.startswith("weights-00000002.json.checksum.")


def test_non_finite_weights_are_not_saved(tmp_path: Path) -> None:
    store = CheckpointStore(tmp_path)
    store.save(make_weights(1))
    bad = RbfWeights.create(np.full((6, 2), np.nan), CENTRES, WIDTHS, FP)
    with pytest.raises(wf.WeightsCorrupt):
        store.save(bad)
    assert names(tmp_path) == ["weights-00000001.json"]


# --------------------------------------------------------------------------- loading


def test_corrupt_newest_is_moved_aside_and_previous_loaded(tmp_path: Path) -> None:
    store = CheckpointStore(tmp_path)
    for i in range(1, 4):
        store.save(make_weights(i))
    newest = store.path_for(3)
    corrupt_checksum(newest)
    damaged = newest.read_bytes()

    result = CheckpointStore(tmp_path).load_newest(SHAPE)
    assert result is not None
    w, path = result
    assert path == store.path_for(2)
    assert w.weights.tobytes() == make_weights(2).weights.tobytes()
    assert not newest.exists()
    moved = list((tmp_path / "rejected").iterdir())
    assert len(moved) == 1
    assert moved[0].read_bytes() == damaged  # kept, byte-identical
    assert moved[0].name.startswith("weights-00000003.json.checksum.")
    # The next save does not reuse the rejected generation number.
    assert store.save(make_weights(4)).name == "weights-00000004.json"


def test_rejections_are_reported(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    store = CheckpointStore(tmp_path)
    for i in range(1, 4):
        store.save(make_weights(i))
    store.path_for(3).write_bytes(store.path_for(3).read_bytes()[:100])  # truncated
    corrupt_checksum(store.path_for(2))
    with caplog.at_level("WARNING", logger="rbfbot.checkpoint"):
        result = store.load_newest(SHAPE)
    assert result is not None and result[1] == store.path_for(1)
    assert [(r.path.name, r.code) for r in store.last_rejections] == [
        ("weights-00000003.json", "parse"),
        ("weights-00000002.json", "checksum"),
    ]
    assert all(r.moved_to is not None and r.moved_to.exists() for r in store.last_rejections)
    assert "weights-00000003.json" in caplog.text and "weights-00000002.json" in caplog.text


def test_generations_that_do_not_fit_are_moved_aside(tmp_path: Path) -> None:
    store = CheckpointStore(tmp_path)
    store.save(make_weights(1))
    store.save(make_weights(2, fingerprint="old-config"))
    store.save(make_weights(3, outputs=3))
    result = store.load_newest(SHAPE)
    assert result is not None and result[1] == store.path_for(1)
    assert [r.code for r in store.last_rejections] == ["shape", "fingerprint"]
    assert sorted(p.name.split(".")[2] for p in store.rejected_dir.iterdir()) == [
        "fingerprint",
        "shape",
    ]


def test_nothing_valid_returns_none_and_deletes_nothing(tmp_path: Path) -> None:
    store = CheckpointStore(tmp_path)
    for i in range(1, 4):
        store.save(make_weights(i))
    for _, path in store.generations():
        corrupt_checksum(path)
    assert store.load_newest(SHAPE) is None
    assert len(store.last_rejections) == 3
    assert store.generations() == []
    assert len(list(store.rejected_dir.iterdir())) == 3


def test_missing_folder_is_a_cold_start(tmp_path: Path) -> None:
    store = CheckpointStore(tmp_path / "nope")
    assert store.load_newest(SHAPE) is None
    assert store.list() == []
    assert store.reset() is None
    assert not (tmp_path / "nope").exists()


def test_rejected_names_are_unique(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(cs, "_timestamp", lambda: "20250101T000000.000000Z")
    store = CheckpointStore(tmp_path)
    contents = []
    for round_ in range(3):
        path = store.path_for(7)
        path.write_bytes(f"garbage {round_}".encode())
        contents.append(path.read_bytes())
        assert store.load_newest(SHAPE) is None
    moved = sorted(store.rejected_dir.iterdir())
    assert [p.name for p in moved] == [
        "weights-00000007.json.parse.20250101T000000.000000Z",
        "weights-00000007.json.parse.20250101T000000.000000Z.1",
        "weights-00000007.json.parse.20250101T000000.000000Z.2",
    ]
    assert sorted(p.read_bytes() for p in moved) == sorted(contents)


def test_move_aside_without_hard_links(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def no_link(src: object, dst: object) -> None:
        raise PermissionError("no hard links here")

    monkeypatch.setattr(os, "link", no_link)
    monkeypatch.setattr(cs, "_timestamp", lambda: "T")
    store = CheckpointStore(tmp_path)
    for _ in range(2):
        store.path_for(1).write_bytes(b"{")
        assert store.load_newest(SHAPE) is None
    assert sorted(p.name for p in store.rejected_dir.iterdir()) == [
        "weights-00000001.json.parse.T",
        "weights-00000001.json.parse.T.1",
    ]


def test_temp_files_are_ignored_and_removed(tmp_path: Path) -> None:
    store = CheckpointStore(tmp_path)
    store.save(make_weights(1))
    partial = tmp_path / ".weights-00000002.json.abc123.tmp"
    partial.write_bytes(wf.dumps(make_weights(2))[:50])
    unrelated = tmp_path / "notes.tmp"
    unrelated.write_text("keep me")
    result = store.load_newest(SHAPE)
    assert result is not None and result[1] == store.path_for(1)
    assert store.last_rejections == []
    assert not partial.exists()
    assert unrelated.exists()


# --------------------------------------------------------------------------- inspection


def test_list_and_verify(tmp_path: Path) -> None:
    store = CheckpointStore(tmp_path)
    for i in range(1, 4):
        store.save(make_weights(i))
    corrupt_checksum(store.path_for(2))
    infos = store.list()
    assert [(i.generation, i.valid) for i in infos] == [(1, True), (2, False), (3, True)]
    assert infos[1].reason is not None and "checksum" in infos[1].reason
    assert infos[0].update_count == 1 and infos[0].size > 0 and infos[0].weights is not None
    assert [(i.generation, i.valid, i.code) for i in store.verify()] == [
        (i.generation, i.valid, i.code) for i in infos
    ]  # no shape: integrity only, as list()
    fitting = store.verify(SHAPE)
    assert [(i.valid, i.code) for i in fitting] == [(True, None), (False, "checksum"), (True, None)]
    checked = store.verify(network("other"))
    assert not any(i.valid for i in checked)
    assert [i.code for i in checked] == ["fingerprint", "checksum", "fingerprint"]
    assert checked[0].reason is not None and "fingerprint" in checked[0].reason
    assert checked[0].weights is not None and checked[0].update_count == 1  # intact, no fit
    assert len(store.generations()) == 3  # inspection moves nothing
    assert not store.rejected_dir.exists()


def test_verify_refuses_another_fingerprint_that_only_force_accepts(tmp_path: Path) -> None:
    store = CheckpointStore(tmp_path)
    path = store.save(make_weights(1, fingerprint="old-config"))
    other_robot = network(FP)  # same network, configuration changed since the save
    (info,) = store.verify(other_robot)
    assert not info.valid and info.code == "fingerprint"
    assert info.reason is not None and "--force" in info.reason
    assert info.weights is not None and info.weights.fingerprint == "old-config"
    direct = inspect_file(path, other_robot)
    assert (direct.generation, direct.valid, direct.code) == (1, False, "fingerprint")
    assert inspect_file(path).valid and store.verify(network("old-config"))[0].valid
    # --force overrides the fingerprint only: weights of another network stay refused.
    wf.check_fits(info.weights, other_robot, source=str(path), force=True)
    with pytest.raises(wf.WeightsMismatch) as exc:
        wf.check_fits(info.weights, network(FP, CENTRES + 0.1), source=str(path), force=True)
    assert exc.value.code == "centres" and str(exc.value).startswith(f"{path}: ")
    # verify and load_newest never force: the file is refused and, by loading, moved aside.
    assert store.load_newest(other_robot) is None
    assert [(r.path, r.code) for r in store.last_rejections] == [(path, "fingerprint")]
    assert store.generations() == []


def test_reset_archives_everything(tmp_path: Path) -> None:
    store = CheckpointStore(tmp_path, keep=3)
    for i in range(1, 5):
        store.save(make_weights(i))
    (tmp_path / ".weights-00000005.json.x.tmp").write_bytes(b"{")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    dest = store.reset()
    assert dest is not None and dest.parent == tmp_path / "archive"
    assert {p.name: p.read_bytes() for p in dest.iterdir()} == before
    assert names(tmp_path) == []
    assert store.load_newest(SHAPE) is None  # the next start is cold
    assert store.reset() is None
    # Numbering continues after a reset; a second reset gets its own folder.
    assert store.save(make_weights(9)).name == "weights-00000005.json"
    dest2 = CheckpointStore(tmp_path).reset()
    assert dest2 is not None and dest2 != dest and dest.exists()


# --------------------------------------------------------------------------- CLI


def run_cli(*argv: str) -> tuple[int, str]:
    parser = argparse.ArgumentParser(prog="rbfbot")
    add_weights_subparser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(list(argv))
    buffer = io.StringIO()
    code = args.func(args, console=Console(file=buffer, width=250, color_system=None))
    return code, buffer.getvalue()


HEALTHY = Health("RUNNING", 0.002, 1.5, 0, 10.0).as_meta()


def healthy_weights(seed: int) -> RbfWeights:
    w = make_weights(seed)
    return dataclasses.replace(w, meta={**w.meta, **HEALTHY})


def test_cli_show_verify_reset(tmp_path: Path) -> None:
    store = CheckpointStore(tmp_path)
    for i in range(1, 4):
        store.save(healthy_weights(i))
    code, out = run_cli("weights", "show", "--dir", str(tmp_path))
    assert code == 0
    assert FP[:10] in out and "6,2->2" in out and f"{make_weights(3).frobenius_norm:.4g}" in out
    assert "rho" in out and "1.58/0.90" not in out  # no estimate stored: "-"
    with_gain = CheckpointStore(tmp_path / "gain")
    with_gain.save(dataclasses.replace(healthy_weights(4), meta={
        **healthy_weights(4).meta, "rho_v": "1.5818", "rho_w": "0.9"}))
    code, out = run_cli("weights", "show", "--dir", str(with_gain.folder))
    assert code == 0 and "1.58/0.90" in out

    code, out = run_cli("weights", "verify", "--dir", str(tmp_path))
    assert code == 0 and out.count("OK") == 3

    code, out = run_cli("weights", "verify", "--dir", str(store.path_for(2)))
    assert code == 0

    corrupt_checksum(store.path_for(3))
    code, out = run_cli("weights", "verify", "--dir", str(tmp_path))
    assert code == 1 and "BAD" in out and "weights-00000003.json" in out
    code, out = run_cli("weights", "show", "--dir", str(store.path_for(3)))
    assert code == 0 and "checksum" in out
    assert len(store.generations()) == 3  # the CLI inspection moves nothing

    code, out = run_cli("weights", "reset", "--dir", str(tmp_path))
    assert code == 0 and "archive" in out
    assert store.generations() == []
    code, out = run_cli("weights", "verify", "--dir", str(tmp_path))
    assert code == 1

    assert run_cli("weights", "show", "--dir", str(tmp_path / "missing"))[0] == 2
    (tmp_path / "f.json").write_text("{}")
    assert run_cli("weights", "reset", "--dir", str(tmp_path / "f.json"))[0] == 2


def test_cli_requires_a_command_and_dir() -> None:
    parser = argparse.ArgumentParser(prog="rbfbot")
    add_weights_subparser(parser.add_subparsers(dest="command"))
    with pytest.raises(SystemExit):
        parser.parse_args(["weights"])
    args = parser.parse_args(["weights", "verify", "--dir", "x"])
    assert args.func is run_weights and args.weights_command == "verify"
    # --dir may come from --config instead, so only running without either is an error.
    for command in ("show", "verify", "reset"):
        code, out = run_cli("weights", command)
        assert code == 2 and "give --dir" in out


# --------------------------------------------------------------------------- crash safety

CHILD = r"""
import os
import signal
import sys

import numpy as np

from firmware_py.persistence.checkpoint_store import CheckpointStore
from firmware_py.persistence.weights_file import NetworkShape

folder, seed, kill_at = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
if kill_at > 0:
    # Die by SIGKILL just before or just after the kill_at-th file-system step.
    steps = [0]

    def step():
        steps[0] += 1
        if steps[0] == kill_at:
            os.kill(os.getpid(), signal.SIGKILL)

    def wrap(fn):
        def inner(*args, **kwargs):
            step()
            result = fn(*args, **kwargs)
            step()
            return result

        return inner

    for name in ("fsync", "replace", "rename", "link", "unlink"):
        setattr(os, name, wrap(getattr(os, name)))

rng = np.random.default_rng(seed)
centres = np.linspace(-1.0, 1.0, 12).reshape(6, 2)
shape = NetworkShape(centres=tuple(tuple(row) for row in centres.tolist()),
                     widths=(0.5, 0.75), n_outputs=2, fingerprint="crash-test")
store = CheckpointStore(folder, keep=3)
sys.stdout.write("ready\n")
sys.stdout.flush()
n = 0
while True:
    n += 1
    scale = 10.0 ** rng.integers(-6, 6)
    w = shape.record(rng.normal(size=(6, 2)) * scale, n, meta={"seed": str(seed)})
    store.save(w)
"""


class KillChecker:
    """Runs the saving child, kills it, and checks what a fresh process would load."""

    def __init__(self, tmp_path: Path) -> None:
        self.folder = tmp_path / "ckpt"
        self.root = str(Path(__file__).resolve().parents[2])
        self.env = dict(os.environ)
        self.env["PYTHONPATH"] = self.root + os.pathsep + self.env.get("PYTHONPATH", "")
        self.saved_before = False
        self.last_generation = 0
        self.kills_with_data = 0
        self.temp_leftovers = 0

    def run(self, seed: int, delay_s: float | None = None, kill_at: int = 0) -> None:
        """Kill after ``delay_s`` from the parent, or let the child kill itself (kill_at)."""
        proc = subprocess.Popen(
            [sys.executable, "-c", CHILD, str(self.folder), str(seed), str(kill_at)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=self.env,
            cwd=self.root,
        )
        try:
            assert proc.stdout is not None
            ready, _, _ = select.select([proc.stdout], [], [], 20.0)
            assert ready, "child did not start"
            line = proc.stdout.readline()
            if delay_s is not None:
                assert line == b"ready\n", proc.communicate(timeout=5)[1].decode()
                time.sleep(delay_s)
                assert proc.poll() is None, proc.communicate(timeout=5)[1].decode()
                proc.send_signal(signal.SIGKILL)
            _, err = proc.communicate(timeout=20)
            assert proc.returncode == -signal.SIGKILL, err.decode()
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
            for stream in (proc.stdout, proc.stderr):
                if stream is not None:
                    stream.close()
        self.check(seed)

    def check(self, seed: int) -> None:
        if self.folder.exists():
            self.temp_leftovers += len(list(self.folder.glob(".*.tmp")))
        store = CheckpointStore(self.folder, keep=3)
        result = store.load_newest(network("crash-test"))
        assert store.last_rejections == [], (seed, store.last_rejections)
        if self.saved_before:
            assert result is not None, f"run {seed}: no valid generation left"
        if result is not None:
            w, path = result
            generation = generation_of(path.name)
            assert generation is not None and generation >= self.last_generation
            assert w.update_count >= 1 and np.isfinite(w.weights).all()
            self.last_generation = generation
            self.saved_before = True
            self.kills_with_data += 1
        assert not (self.folder / "rejected").exists()


KILLS = 40
SELF_KILLS = 20


@pytest.mark.skipif(os.name != "posix", reason="needs SIGKILL")
def test_sigkill_at_random_moments_never_loses_the_newest_valid_generation(
    tmp_path: Path,
) -> None:
    """SIGKILL a child that saves in a tight loop, then load as a fresh process would.

    This checks atomicity against process death (the page cache survives); durability
    against power loss rests on the fsync calls, which no test here can exercise.
    """
    rng = random.Random(20240611)
    checker = KillChecker(tmp_path)
    started = time.monotonic()
    for seed in range(KILLS):
        checker.run(seed, delay_s=rng.uniform(0.0, 0.06))
    assert checker.kills_with_data >= KILLS // 2, "too few kills happened after a save"
    print(f"{KILLS} kills in {time.monotonic() - started:.1f} s, {checker.temp_leftovers} "
          "left a partial temp file")


@pytest.mark.skipif(os.name != "posix", reason="needs SIGKILL")
def test_sigkill_between_file_system_steps(tmp_path: Path) -> None:
    """The child kills itself right before or after a chosen fsync/replace/link/unlink.

    Random delays rarely land in the short gaps between steps; this hits each gap
    (tmp written but not renamed, renamed but folder not synced, mid-prune, ...).
    """
    rng = random.Random(7)
    checker = KillChecker(tmp_path)
    for seed in range(SELF_KILLS):
        checker.run(1000 + seed, kill_at=rng.randint(1, 60))
    assert checker.kills_with_data >= SELF_KILLS // 2



def test_only_healthy_generations_are_verified_and_warm_started(tmp_path: Path) -> None:
    """A generation records the health it was taken in; verify and the warm start judge
    it: a diverged one (huge error, huge norm), one taken outside RUNNING or one without a
    record is refused with the reason, and the newest good one is loaded instead."""
    store = CheckpointStore(tmp_path)
    good = healthy_weights(1)
    store.save(good)
    bad = {
        "diverged": Health("RUNNING", 0.9, 423.0, 0, 10.0),
        "faulted": Health("RUNNING", 0.002, 1.0, 2, 10.0),
        "stopped": Health("SAFE_STOP", 0.002, 1.0, 0, 10.0),
    }
    for i, h in enumerate(bad.values(), start=2):
        w = make_weights(i)
        store.save(dataclasses.replace(w, meta={**w.meta, **h.as_meta()}))
    store.save(make_weights(9))  # no record at all
    policy = HealthPolicy()
    infos = store.verify(SHAPE, policy)
    assert [i.valid for i in infos] == [True, False, False, False, False]
    reasons = [i.reason or "" for i in infos]
    assert "RMS tracking error 0.9 m" in reasons[1]
    assert "fault(s)" in reasons[2] and "SAFE_STOP" in reasons[3]
    assert "no health record" in reasons[4]
    code, out = run_cli("weights", "verify", "--dir", str(tmp_path))
    assert code == 1 and "not worth keeping" in out
    found = store.load_newest(SHAPE, policy)
    assert found is not None and np.array_equal(found[0].weights, good.weights)
    assert found[0].meta == good.meta
    assert sorted(r.code for r in store.last_rejections) == ["unhealthy"] * 4
