"""Tests of the versioned RBF weights file format (firmware_py.persistence.weights_file)."""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from firmware_py.persistence import weights_file as wf
from firmware_py.persistence.weights_file import (
    NetworkShape,
    RbfWeights,
    WeightsCorrupt,
    WeightsError,
    WeightsMismatch,
    check_fits,
    dumps,
    load,
    loads,
    save,
)

CENTRES = np.array([[-0.2, -1.0], [0.0, -0.5], [0.2, 0.0], [0.4, 0.5], [0.6, 1.0], [0.3, 0.0]])
WIDTHS = np.array([0.25, 0.8])
FINGERPRINT = "sha256:" + "ab" * 32


def network(
    centres: object = CENTRES,
    widths: object = WIDTHS,
    n_outputs: int = 2,
    fingerprint: str = FINGERPRINT,
) -> NetworkShape:
    """The network ``make_weights`` fits, with the given parts changed."""
    return NetworkShape(
        centres=tuple(tuple(row) for row in np.asarray(centres, dtype=float).tolist()),
        widths=tuple(np.asarray(widths, dtype=float).tolist()),
        n_outputs=n_outputs,
        fingerprint=fingerprint,
    )


def make_weights(seed: int = 0, **changes: object) -> RbfWeights:
    rng = np.random.default_rng(seed)
    fields: dict[str, object] = {
        "weights": rng.normal(size=(6, 2)) * 10.0 ** rng.integers(-8, 8, size=(6, 2)),
        "centres": CENTRES,
        "widths": WIDTHS,
        "fingerprint": FINGERPRINT,
        "update_count": 12345,
        "created_unix_s": 1_700_000_000.123456,
        "saved_unix_s": 1_700_000_100.654321,
        "meta": {"scenario": "lemniscate", "note": "unicode ok: é ✓"},
    }
    fields.update(changes)
    return RbfWeights(**fields)  # type: ignore[arg-type]


def redump(doc: dict[str, object]) -> bytes:
    """Encode a document with a freshly computed (valid) checksum."""
    doc = {k: v for k, v in doc.items() if k != "checksum"}
    doc["checksum"] = wf.checksum_of(doc)
    return json.dumps(doc).encode()


# --------------------------------------------------------------------------- round trip


def test_round_trip_is_bitwise_exact() -> None:
    tricky = np.array(
        [
            [0.1, -0.0],
            [5e-324, -2.2250738585072014e-308],
            [1.7976931348623157e308, -1e-300],
            [math.pi, -math.e],
            [1.0 / 3.0, 2.0 / 3.0],
            [123456789.123456789, -9.999999999999999e22],
        ]
    )
    for w in (make_weights(1), make_weights(2, weights=tricky)):
        back = loads(dumps(w))
        assert back.weights.tobytes() == w.weights.tobytes()
        assert back.centres.tobytes() == w.centres.tobytes()
        assert back.widths.tobytes() == w.widths.tobytes()
        assert back.weights.dtype == np.float64
        assert back.identical(w)
        assert back.meta == w.meta and back.fingerprint == w.fingerprint
        assert back.update_count == w.update_count
    # -0.0 keeps its sign bit.
    assert math.copysign(1.0, loads(dumps(make_weights(2, weights=tricky))).weights[0, 1]) < 0


def test_save_load_file_round_trip(tmp_path: Path) -> None:
    w = make_weights(3)
    target = tmp_path / "w.json"
    save(target, w)
    assert load(target).identical(w)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w.json"]  # no temp file left
    # Overwriting is atomic and leaves the new content.
    w2 = make_weights(4)
    save(target, w2)
    assert load(target).identical(w2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w.json"]


def test_document_layout_and_checksum_definition() -> None:
    w = make_weights(5)
    data = dumps(w)
    doc = json.loads(data.decode("utf-8"))
    assert doc["format"] == "rbfbot-weights"
    assert doc["version"] == 1
    assert doc["shape"] == {"units": 6, "inputs": 2, "outputs": 2}
    assert np.array(doc["weights"]).shape == (6, 2)
    assert np.array(doc["centres"]).shape == (6, 2)
    assert len(doc["widths"]) == 2
    assert doc["meta"] == w.meta
    body = {k: v for k, v in doc.items() if k != "checksum"}
    canonical = json.dumps(body, sort_keys=True, separators=(",", ":")).encode("utf-8")
    assert doc["checksum"] == "sha256:" + hashlib.sha256(canonical).hexdigest()


def test_arrays_are_copied_and_read_only() -> None:
    src = np.zeros((6, 2))
    w = make_weights(weights=src)
    src[0, 0] = 99.0
    assert w.weights[0, 0] == 0.0
    with pytest.raises(ValueError):
        w.weights[0, 0] = 1.0


def test_inconsistent_shapes_are_refused_in_memory() -> None:
    with pytest.raises(ValueError):
        make_weights(weights=np.zeros(6))
    with pytest.raises(ValueError):
        make_weights(centres=np.zeros((5, 2)))
    with pytest.raises(ValueError):
        make_weights(widths=np.ones(3))
    with pytest.raises(TypeError):
        make_weights(meta={"n": 1})


# --------------------------------------------------------------------------- corruption


def test_checksum_tamper_one_digit_in_a_weight(tmp_path: Path) -> None:
    w = make_weights(6, weights=np.full((6, 2), 0.5) + np.arange(12).reshape(6, 2))
    target = tmp_path / "w.json"
    save(target, w)
    text = target.read_text("utf-8")
    needle = "[6.5, 7.5]"  # row 3 of the weights
    assert text.count(needle) == 1
    target.write_text(text.replace(needle, "[6.5, 7.6]"), "utf-8")
    with pytest.raises(WeightsCorrupt) as info:
        load(target)
    assert info.value.code == "checksum"
    assert str(target) in str(info.value)
    assert "checksum mismatch" in str(info.value)


@pytest.mark.parametrize(
    "key, value",
    [("fingerprint", "other"), ("update_count", 1), ("meta", {}), ("widths", [0.25, 0.81])],
)
def test_checksum_covers_every_field(key: str, value: object) -> None:
    doc = json.loads(dumps(make_weights(7)))
    doc[key] = value
    with pytest.raises(WeightsCorrupt) as info:
        loads(json.dumps(doc).encode(), source="x.json")
    assert info.value.code == "checksum"


def test_layout_changes_keep_the_checksum_valid() -> None:
    w = make_weights(8)
    compact = json.dumps(json.loads(dumps(w)), separators=(",", ":")).encode()
    assert loads(compact).identical(w)


def test_truncated_file_is_corrupt_at_every_length(tmp_path: Path) -> None:
    data = dumps(make_weights(9))
    target = tmp_path / "w.json"
    # Anything shorter than the document up to its closing brace is damaged.
    end = data.rindex(b"}")
    for cut in range(end):
        with pytest.raises(WeightsCorrupt):
            loads(data[:cut], source="cut")
    target.write_bytes(data[: len(data) // 2])
    with pytest.raises(WeightsCorrupt) as info:
        load(target)
    assert info.value.code == "parse" and str(target) in str(info.value)


@pytest.mark.parametrize(
    "data, code",
    [
        (b"", "parse"),
        (b"   \n", "parse"),
        (b"\xff\xfe{}", "parse"),
        (b"[1, 2]", "format"),
        (b'{"format": "something-else", "version": 1}', "format"),
        (b'{"format": "rbfbot-weights"}', "version"),
        (b'{"format": "rbfbot-weights", "version": true}', "version"),
        (b'{"format": "rbfbot-weights", "version": 1}', "checksum"),
        (b'{"format": "rbfbot-weights", "version": 1, "checksum": "md5:00"}', "checksum"),
        (b'{"format": "rbfbot-weights", "format": "rbfbot-weights"}', "parse"),
    ],
)
def test_garbage_is_corrupt(data: bytes, code: str) -> None:
    with pytest.raises(WeightsCorrupt) as info:
        loads(data, source="garbage.json")
    assert info.value.code == code
    assert str(info.value).startswith("garbage.json: ")
    assert isinstance(info.value, WeightsError)


def test_other_version_is_refused_even_with_a_valid_checksum() -> None:
    doc = json.loads(dumps(make_weights(10)))
    doc["version"] = 2
    with pytest.raises(WeightsCorrupt) as info:
        loads(redump(doc))
    assert info.value.code == "version" and "unsupported version 2" in str(info.value)


@pytest.mark.parametrize(
    "mutate",
    [
        lambda d: d.update(extra="x"),
        lambda d: d.pop("meta"),
        lambda d: d.update(shape={"units": 5, "inputs": 2, "outputs": 2}),
        lambda d: d.update(shape={"units": 6, "inputs": 2, "outputs": 0}),
        lambda d: d["weights"].pop(),
        lambda d: d["weights"][0].append(1.0),
        lambda d: d["weights"][0].__setitem__(0, "1.0"),
        lambda d: d["weights"][0].__setitem__(0, True),
        lambda d: d.update(widths=[0.25, 0.0]),
        lambda d: d.update(widths=[0.25]),
        lambda d: d.update(update_count=1.5),
        lambda d: d.update(update_count=-1),
        lambda d: d.update(fingerprint=7),
        lambda d: d.update(meta={"a": 1}),
        lambda d: d.update(saved_unix_s="now"),
    ],
)
def test_malformed_documents_with_valid_checksum_are_corrupt(mutate: object) -> None:
    doc = json.loads(dumps(make_weights(11)))
    mutate(doc)  # type: ignore[operator]
    with pytest.raises(WeightsCorrupt) as info:
        loads(redump(doc), source="m.json")
    assert info.value.code == "invalid"


# --------------------------------------------------------------------------- non-finite


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("field", ["weights", "centres", "widths"])
def test_non_finite_is_refused_on_save(tmp_path: Path, bad: float, field: str) -> None:
    w = make_weights(12)
    arr = np.array(getattr(w, field))
    arr.flat[-1] = bad
    broken = make_weights(12, **{field: arr})
    with pytest.raises(WeightsCorrupt) as info:
        dumps(broken)
    assert info.value.code == "nonfinite"
    target = tmp_path / "w.json"
    save(target, w)
    before = target.read_bytes()
    with pytest.raises(WeightsCorrupt) as info:
        save(target, broken)
    assert str(target) in str(info.value) and field in str(info.value)
    assert target.read_bytes() == before  # old file untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w.json"]


def test_non_finite_time_is_refused_on_save() -> None:
    with pytest.raises(WeightsCorrupt):
        dumps(make_weights(13, saved_unix_s=math.inf))


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity", "1e999", "-1e400"])
def test_non_finite_is_refused_on_load(token: str) -> None:
    text = dumps(make_weights(14)).decode()
    doc = json.loads(text)
    first = repr(doc["weights"][0][0])
    assert text.count(first) == 1
    with pytest.raises(WeightsCorrupt) as info:
        loads(text.replace(first, token, 1).encode(), source="nf.json")
    assert info.value.code == "nonfinite"
    assert "nf.json" in str(info.value)


# --------------------------------------------------------------------------- fitting


def test_network_shape_dims_and_record() -> None:
    shape = network()
    assert shape.dims == (6, 2, 2) == make_weights(15).shape
    assert (shape.n_units, shape.n_inputs, shape.n_outputs) == (6, 2, 2)
    assert network(n_outputs=3, widths=[1.0, 2.0]).dims == (6, 2, 3)
    weights = np.arange(12.0).reshape(6, 2)
    w = shape.record(weights, 42, created_unix_s=1000.0, meta={"scenario": "s"})
    assert w.weights.tobytes() == weights.tobytes()
    assert w.centres.tobytes() == CENTRES.tobytes() and w.widths.tobytes() == WIDTHS.tobytes()
    assert (w.fingerprint, w.update_count, w.meta) == (FINGERPRINT, 42, {"scenario": "s"})
    assert w.created_unix_s == 1000.0 and w.saved_unix_s > 1000.0
    check_fits(loads(dumps(w)), shape)
    fresh = shape.record(weights, 0)
    assert fresh.created_unix_s == fresh.saved_unix_s and fresh.meta == {}


def test_the_input_gain_estimate_rides_in_meta_bit_for_bit() -> None:
    rho = (1.5818765432109876, 0.1 + 0.2)
    w = network().record(np.zeros((6, 2)), 7, meta={"scenario": "s"}, gain_estimate=rho)
    back = loads(dumps(w))
    assert wf.gain_estimate_of(back) == rho  # shortest reprs: the same floats
    assert back.meta["scenario"] == "s"
    assert wf.gain_estimate_of(network().record(np.zeros((6, 2)), 7)) is None


@pytest.mark.parametrize("meta", [
    {"rho_v": "nan", "rho_w": "1.0"},
    {"rho_v": "1.2", "rho_w": "0"},
    {"rho_v": "-1.2", "rho_w": "1.0"},
    {"rho_v": "heavy", "rho_w": "1.0"},
    {"rho_v": "1.2"},  # the pair comes together
])
def test_a_bad_input_gain_estimate_is_refused_on_save_and_on_load(meta: dict[str, str]) -> None:
    with pytest.raises(WeightsCorrupt) as info:
        dumps(make_weights(16, meta=meta))
    assert info.value.code == "invalid" and "rho_" in str(info.value)
    doc = json.loads(dumps(make_weights(16)))
    doc["meta"] = meta
    with pytest.raises(WeightsCorrupt) as info:
        loads(redump(doc), source="g.json")
    assert info.value.code == "invalid" and "g.json" in str(info.value)


def test_check_fits_accepts_the_same_network() -> None:
    w = make_weights(15)
    check_fits(w, network())
    check_fits(w, network(CENTRES.copy(), WIDTHS.copy()), source="gen.json", force=False)
    check_fits(w, network(centres=CENTRES + 1e-15, widths=WIDTHS * (1 + 1e-12)))  # float noise


@pytest.mark.parametrize(
    "shape, code",
    [
        (network(centres=np.vstack([CENTRES, [[0.8, 1.5]]])), "shape"),  # 7 units
        (network(centres=CENTRES[:5]), "shape"),  # 5 units
        (network(centres=np.hstack([CENTRES, CENTRES[:, :1]]), widths=[0.25, 0.8, 1.0]), "shape"),
        (network(n_outputs=1), "shape"),
        (network(centres=CENTRES + 0.01), "centres"),
        (network(centres=np.hstack([CENTRES, CENTRES[:, :1]])), "centres"),  # 6 x 3 centres
        (network(widths=[0.25, 0.9]), "widths"),
        (network(fingerprint="changed"), "fingerprint"),
    ],
)
def test_check_fits_rejects_another_network(shape: NetworkShape, code: str) -> None:
    w = make_weights(16)
    with pytest.raises(WeightsMismatch) as info:
        check_fits(w, shape, source="gen.json")
    assert info.value.code == code
    assert str(info.value).startswith("gen.json: ")


def test_check_fits_force_overrides_the_fingerprint_only() -> None:
    w = make_weights(16)
    other_robot = network(fingerprint="changed")
    check_fits(w, other_robot, force=True)
    with pytest.raises(WeightsMismatch) as info:
        check_fits(w, other_robot)
    assert info.value.code == "fingerprint"
    for shape, code in [
        (network(n_outputs=1, fingerprint="changed"), "shape"),
        (network(centres=CENTRES[:5]), "shape"),
        (network(centres=CENTRES + 0.01, fingerprint="changed"), "centres"),
        (network(widths=[0.25, 0.9], fingerprint="changed"), "widths"),
    ]:
        with pytest.raises(WeightsMismatch) as info:
            check_fits(w, shape, source="gen.json", force=True)
        assert info.value.code == code
        assert str(info.value).startswith("gen.json: ")


def test_wrong_shape_file_is_a_mismatch(tmp_path: Path) -> None:
    w = make_weights(17, weights=np.ones((6, 3)))
    target = tmp_path / "w.json"
    save(target, w)
    loaded = load(target)
    assert loaded.shape == (6, 2, 3)
    with pytest.raises(WeightsMismatch, match=r"6 units x 2 inputs -> 3 outputs"):
        check_fits(loaded, network(), source=str(target))
    with pytest.raises(WeightsMismatch, match=r"6 units x 2 inputs -> 3 outputs"):
        check_fits(loaded, network(), source=str(target), force=True)
    check_fits(loaded, network(n_outputs=3), source=str(target))


# --------------------------------------------------------------------------- atomicity


def test_failed_replace_leaves_old_file_and_no_temp(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / "w.json"
    save(target, make_weights(18))
    before = target.read_bytes()

    def boom(src: object, dst: object) -> None:
        raise OSError("simulated failure")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="simulated"):
        save(target, make_weights(19))
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w.json"]


def test_fsync_dir_is_still_exported() -> None:
    from firmware_py.core import files

    assert wf.fsync_dir is files.fsync_dir and "fsync_dir" in wf.__all__


def test_create_sets_both_times() -> None:
    w = RbfWeights.create(np.zeros((6, 2)), CENTRES, WIDTHS, "fp", now=42.0)
    assert w.created_unix_s == w.saved_unix_s == 42.0
    assert w.update_count == 0 and w.meta == {}
    assert w.stamped(50.0).saved_unix_s == 50.0
    assert w.stamped(50.0).created_unix_s == 42.0
    assert w.frobenius_norm == 0.0
