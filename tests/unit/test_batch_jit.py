"""The batch runner's compiled kernel (firmware_py.sim.batch_jit) against single runs.

Robot i of a jit batch must give the numbers of ``run_scenario`` on robot i's scenario:
every column of the full-rate record within 1e-9, over robots that differ in mass and
inertia, start, encoder (resolution, filter, noise seed), events (push, wheel torque
pulse, payload), transport delay, limits and RBF settings; with the RBF and PD laws and a
shared and per-robot reference; the RBF law with and without the learnt input gain
(``gain_adapt``: the least-squares identifier, the gradient law), whose final rho_hat must
agree too. A law the kernel has no lanes form of is refused by name (the serial engine
runs it). Runs are short (the first test compiles the kernel,
or loads it from numba's cache).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
import pytest
from batch_checks import TOL, assert_matches_single_runs, assert_same_record, settle_at

from firmware_py.cli.batch import add_batch_subparser
from firmware_py.control.references import ReferenceSpec
from firmware_py.core import jit
from firmware_py.core.scenario_base import StartSpec
from firmware_py.sim import batch_jit
from firmware_py.sim.batch import run_batch, spread, variant
from firmware_py.sim.runner import COLUMNS, RunResult, run_scenario
from firmware_py.sim.scenario import SimScenario, load_sim_scenario
from sim_target.physics.encoder import EncoderSpec
from sim_target.physics.events import EventSpec
from sim_target.physics.plant import PlantOptions
from tools.bench.bench_sim import shortened

needs_numba = pytest.mark.skipif(
    not batch_jit.AVAILABLE, reason=f"numba is not installed ({batch_jit.INSTALL})")


def _gain(res: SimScenario, adapt: bool, law: str = "identifier") -> SimScenario:
    """``res`` with the learnt input gain pinned on (``law``) or off."""
    c = res.controller
    return variant(res, controller=dataclasses.replace(
        c, rbf=dataclasses.replace(c.rbf, gain_adapt=adapt, gain_law=law)))


def _assert_same_gain(batch_rho: np.ndarray, single: RunResult, i: int) -> None:
    rbf = single.stack.rbf
    assert rbf is not None
    np.testing.assert_allclose(batch_rho, rbf.gain_estimate, rtol=0, atol=TOL,
                               err_msg=f"robot {i}")


def _varied(res: SimScenario) -> list[SimScenario]:
    """Four robots of one shape that differ in everything a robot may have of its own."""
    tr, c = res.plant.true_robot, res.controller
    opts = res.plant.config.plant
    return [
        res,
        variant(res, true_robot=dataclasses.replace(tr, mass_kg=6.5, yaw_inertia_kgm2=0.07,
                                                    com_offset_m=0.05),
                events=(EventSpec(at_s=0.6, kind="force", magnitude_n=12.0,
                                  direction_deg=60.0, duration_s=0.05),
                        EventSpec(at_s=1.2, kind="payload", mass_kg=2.0, inertia_kgm2=0.02)),
                plant_options=dataclasses.replace(opts, delay_steps=2)),
        variant(res, encoder=EncoderSpec(vel_noise_turns_s=0.01, vel_filter_tau_s=0.003,
                                         seed=7),
                start=StartSpec(pose=(0.8, 2.9, 10.0), velocity=(0.0, 0.0)),
                controller=dataclasses.replace(
                    c, rbf=dataclasses.replace(c.rbf, learning_rate=120.0, sigma=0.01,
                                               weight_bound=0.05),
                    kanayama=dataclasses.replace(c.kanayama, ky=5.0),
                    limits=dataclasses.replace(c.limits, accel_m_s2=1.0))),
        variant(res, events=(EventSpec(at_s=0.3, kind="wheel_torque", right_nm=0.5,
                                       duration_s=0.2),),
                encoder=EncoderSpec(counts_per_rev=2048, vel_noise_turns_s=0.005, seed=3),
                nominal=dataclasses.replace(res.nominal, mass_kg=4.5),
                true_robot=dataclasses.replace(tr, mass_kg=4.2, yaw_inertia_kgm2=0.04),
                plant_options=dataclasses.replace(opts, delay_steps=1)),
    ]


@needs_numba
@pytest.mark.timeout(240)
def test_jit_equals_single_runs_rbf() -> None:
    """2 s (two kernel blocks) of the lemniscate, RBF, every column and the summaries."""
    res = settle_at(shortened(load_sim_scenario("lemniscate_short"), 2.0), 1.0)
    robots = _varied(_gain(res, False))
    batch = run_batch(robots, record=True, engine="jit")
    assert batch.engine == "jit" and batch.note is None
    assert batch.data is not None and batch.data.shape == (2000, 4, len(COLUMNS))
    assert_matches_single_runs(batch, robots)
    assert np.all(batch.gain_estimate == 1.0)  # gain_adapt off: rho_hat = 1
    # the robots really differ, the projection acted on robot 2, robot 1's payload counted
    finals = batch.data[-1, :, COLUMNS.index("x_true_m")]
    assert len({round(float(x), 6) for x in finals}) == 4
    assert batch.col("weight_norm")[:, 2].max() == pytest.approx(0.05, rel=1e-9)
    changed = [p != s.true_robot for p, s in zip(batch.true_params, robots)]
    assert changed == [False, True, False, False]  # robot 1's payload, and only it
    assert batch.true_params[1].mass_kg == pytest.approx(8.5)


@needs_numba
@pytest.mark.timeout(240)
def test_jit_equals_single_runs_with_the_gain_identifier() -> None:
    """gain_adapt on, the least-squares identifier: robots with mass and inertia spread and
    payload events, with and without encoder noise, pushes and pulses (the gate restarts
    the filters): every column and the final rho_hat agree with the single runs."""
    res = settle_at(shortened(load_sim_scenario("lemniscate_short"), 3.0), 1.5)
    tr = res.plant.true_robot
    base = _gain(res, True, "identifier")
    heavy = variant(base, true_robot=dataclasses.replace(tr, mass_kg=tr.mass_kg * 1.3,
                                                         yaw_inertia_kgm2=tr.yaw_inertia_kgm2
                                                         * 0.8),
                    events=(EventSpec(at_s=0.9, kind="payload", mass_kg=1.5,
                                      inertia_kgm2=0.01),))
    robots = [*_varied(base), heavy,
              variant(heavy, encoder=EncoderSpec(vel_noise_turns_s=0.01, seed=5),
                      events=(EventSpec(at_s=0.5, kind="force", magnitude_n=15.0,
                                        direction_deg=-30.0, duration_s=0.05),
                              EventSpec(at_s=2.0, kind="payload", mass_kg=-1.0,
                                        inertia_kgm2=-0.005)))]
    assert all(r.controller.rbf.gain_adapt and r.controller.rbf.gain_law == "identifier"
               for r in robots)
    batch = run_batch(robots, record=True, engine="jit")
    assert batch.engine == "jit" and batch.note is None
    assert batch.data is not None
    for i, sc in enumerate(robots):
        single = run_scenario(sc)
        assert_same_record(batch.data[:, i, :], single.data, i)
        _assert_same_gain(batch.gain_estimate[i], single, i)
        for key in ("rms_pos_err_after_settle_m", "max_pos_err_m", "peak_torque_nm",
                    "final_weight_norm"):
            assert batch.summaries[i][key] == pytest.approx(single.summary[key], rel=1e-9,
                                                            abs=1e-12), key
        assert single.stack.rbf is not None and single.stack.rbf.identifier is not None
        np.testing.assert_allclose(batch.weights[i], single.stack.rbf.weights,
                                   rtol=0, atol=TOL)
    # the identifier acted: rho_hat moved off 1 on the robots unlike their nominal one
    # (the heavy ones' rho_v well above), and stayed near 1 on the nominal robot
    rho = batch.gain_estimate
    assert np.all(np.abs(rho[[1, 3, 4, 5]] - 1.0).max(axis=1) > 0.05)
    assert rho[1, 0] > 1.2 and rho[4, 0] > 1.2
    assert np.all(np.abs(rho[0] - 1.0) < 0.01)
    changed = [p != s.true_robot for p, s in zip(batch.true_params, robots)]
    assert sum(changed) == 3  # the payload of _varied's robot 1 and of both heavy ones


@needs_numba
@pytest.mark.timeout(120)
def test_jit_equals_single_runs_with_the_gradient_gain_law() -> None:
    """gain_adapt on, ``gain_law: gradient``: columns and rho_hat as the single runs."""
    res = settle_at(shortened(load_sim_scenario("lemniscate_short"), 1.5), 0.5)
    robots = _varied(_gain(res, True, "gradient"))
    batch = run_batch(robots, record=True, engine="jit")
    assert batch.engine == "jit" and batch.data is not None
    for i, sc in enumerate(robots):
        single = run_scenario(sc)
        assert_same_record(batch.data[:, i, :], single.data, i)
        _assert_same_gain(batch.gain_estimate[i], single, i)
    assert np.all(np.abs(batch.gain_estimate - 1.0).max(axis=1) > 1e-4)


@needs_numba
@pytest.mark.timeout(120)
def test_jit_equals_single_runs_pd_on_a_sinusoid() -> None:
    """The stable PD on the sinusoid with pushes, noise and a delay."""
    base = load_sim_scenario("sinusoid_push").with_laws("pd")
    res = variant(shortened(base, 1.5), events=(
        EventSpec(at_s=0.5, kind="force", magnitude_n=10.0, direction_deg=45.0,
                  duration_s=0.05),))
    robots = [res, variant(res, true_robot=dataclasses.replace(res.true_robot, mass_kg=5.5),
                           encoder=EncoderSpec(vel_noise_turns_s=0.02, seed=11),
                           plant_options=PlantOptions(delay_steps=3))]
    batch = run_batch(robots, record=True, engine="jit")
    assert batch.data is not None and batch.engine == "jit"
    for i, sc in enumerate(robots):
        assert_same_record(batch.data[:, i, :], run_scenario(sc).data, i)


@needs_numba
@pytest.mark.timeout(120)
def test_jit_equals_single_runs_with_a_reference_per_robot() -> None:
    """Circles of different radius and centre (the reference sampled per robot), the
    literal PD form included, and a Bernoulli lemniscate (one shared reference)."""
    base = settle_at(shortened(load_sim_scenario("circle"), 1.0), 0.5)
    robots = [dataclasses.replace(base, scenario=dataclasses.replace(
        base.scenario, reference=ReferenceSpec(kind="circle", centre=(0.1 * k, 0.0),
                                               amplitude_m=1.0 + 0.5 * k, period_s=40.0)))
        for k in range(3)]
    for law in ("rbf", "pd"):
        batch = run_batch(robots, record=True, torque=law, engine="jit")
        assert batch.data is not None and batch.engine == "jit"
        for i, sc in enumerate(robots):
            assert_same_record(batch.data[:, i, :], run_scenario(sc, torque=law).data, i)
    c = base.controller
    literal = dataclasses.replace(c, torque="pd", pd=dataclasses.replace(c.pd, form="literal"))
    bern = ReferenceSpec(kind="lemniscate_bernoulli", centre=(0.0, 0.0), amplitude_m=1.0,
                         period_s=60.0)
    one = variant(dataclasses.replace(base, scenario=dataclasses.replace(
        base.scenario, reference=bern)), controller=literal)
    batch = run_batch([one], record=True, engine="jit")
    assert batch.data is not None
    assert_same_record(batch.data[:, 0, :], run_scenario(one).data, 0)


@needs_numba
@pytest.mark.timeout(120)
@pytest.mark.parametrize("gain_adapt", [False, True])
def test_jit_and_serial_engines_agree_and_parallel_equals_serial(gain_adapt: bool) -> None:
    """Streamed figures, W and rho_hat of the kernel against the serial engine (each
    robot's single run); the threaded kernel's numbers equal the one-thread kernel's (long
    enough for the identifier to take a rho_hat)."""
    res = settle_at(shortened(load_sim_scenario("lemniscate_short"), 1.5), 0.5)
    robots = spread(_gain(res, gain_adapt), 20, seed=3)
    fast, one_by_one = run_batch(robots, engine="jit"), run_batch(robots, engine="serial")
    assert (fast.engine, one_by_one.engine) == ("jit", "serial") and fast.data is None
    for a, b in zip(fast.summaries, one_by_one.summaries):
        for key in ("rms_pos_err_after_settle_m", "max_pos_err_m", "peak_torque_nm",
                    "final_weight_norm"):
            assert a[key] == pytest.approx(b[key], rel=1e-9), key
    np.testing.assert_allclose(fast.weights, one_by_one.weights, rtol=0, atol=TOL)
    np.testing.assert_array_equal(fast.update_count, one_by_one.update_count)
    np.testing.assert_allclose(fast.gain_estimate, one_by_one.gain_estimate, rtol=0,
                               atol=TOL)
    assert (fast.gain_estimate != 1.0).any() == gain_adapt
    runs = [batch_jit.run_kernel(robots, [s.plant.make_plant() for s in robots],
                                 parallel=par) for par in (False, True)]
    assert runs[1].threads >= 1
    np.testing.assert_array_equal(runs[0].plant_state, runs[1].plant_state)
    np.testing.assert_array_equal(runs[0].sq_sum, runs[1].sq_sum)
    np.testing.assert_array_equal(runs[0].gain_estimate, runs[1].gain_estimate)


@needs_numba
@pytest.mark.timeout(60)
def test_a_law_without_lanes_is_refused_by_name_never_run_elsewhere() -> None:
    res = shortened(load_sim_scenario("lemniscate_short"), 0.05)
    cases = (([res.with_laws("ct")], "torque law 'ct'"),
             ([res.with_laws(kinematic="positioning_pd")], "kinematic law 'positioning_pd'"))
    for robots, why in cases:
        for engine in ("auto", "jit"):
            with pytest.raises(batch_jit.KernelUnsupported, match=why) as e:
                run_batch(robots, engine=engine)
            assert "--engine serial" in str(e.value) and "\n" not in str(e.value)
        assert run_batch(robots, engine="serial").engine == "serial"
    assert run_batch([res]).engine == "jit"  # supported: auto takes the kernel
    # the learnt input gain, both laws, with the old law beside it
    mixed = [_gain(res, False), _gain(res, True), _gain(res, True, "gradient")]
    assert run_batch(mixed).engine == "jit"


def test_without_numba_jit_fails_at_once_and_auto_runs_robot_by_robot(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Without numba: engine="jit" fails before any work, naming the install command;
    "auto" runs the serial engine and says so."""
    monkeypatch.setattr(batch_jit, "AVAILABLE", False)
    res = shortened(load_sim_scenario("lemniscate_short"), 0.02)
    with pytest.raises(batch_jit.NumbaMissing, match=r"pip install -e '\.\[fast\]'"):
        run_batch([res], engine="jit")
    out = run_batch([res, res])
    assert out.engine == "serial" and "numba is not installed" in (out.note or "")
    with pytest.raises(ValueError, match="engine"):
        run_batch([res], engine="fortran")


@pytest.mark.timeout(60)
def test_batch_command_engine_option(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """``rbfbot batch --engine``: the engine that ran is printed; jit without numba is a
    usage error (status 2) with the install command."""
    p = argparse.ArgumentParser(prog="rbfbot")
    add_batch_subparser(p.add_subparsers(dest="command"))
    argv = ["batch", "lemniscate_short", "-n", "2", "--duration", "0.05"]
    args = p.parse_args([*argv, "--engine", "serial"])
    assert args.func(args) == 0
    assert "(serial)" in capsys.readouterr().out
    if batch_jit.AVAILABLE:
        args = p.parse_args([*argv, "--engine", "jit", "--json", str(tmp_path / "b.json")])
        assert args.func(args) == 0
        assert "(jit)" in capsys.readouterr().out
    monkeypatch.setattr(batch_jit, "AVAILABLE", False)
    args = p.parse_args([*argv, "--engine", "jit"])
    assert args.func(args) == 2
    assert "pip install -e '.[fast]'" in capsys.readouterr().err


@needs_numba
@pytest.mark.timeout(240)
def test_a_cold_cache_is_announced_once(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """Until the kernel is in the cache, ``rbfbot batch`` says on stderr that its first run
    compiles it; the run leaves a marker in the cache folder, and the next run is silent.
    (The folder is a fresh one; the kernel itself is already compiled in this process.)"""
    from numba.core import config

    if not jit.CACHE:
        pytest.skip("numba's cache is not writable here: nothing to announce")
    monkeypatch.setattr(config, "CACHE_DIR", str(tmp_path))
    assert batch_jit.compile_notice(2) is not None
    assert "1-2 min" in (batch_jit.compile_notice(2) or "")
    p = argparse.ArgumentParser(prog="rbfbot")
    add_batch_subparser(p.add_subparsers(dest="command"))
    args = p.parse_args(["batch", "lemniscate_short", "-n", "2", "--duration", "0.05"])
    assert args.func(args) == 0
    assert "compiling the batch kernel" in capsys.readouterr().err
    assert batch_jit.compile_notice(2) is None
    assert list(tmp_path.glob("rbfbot-_advance_*.compiled"))
    assert args.func(args) == 0
    assert "compiling" not in capsys.readouterr().err


@pytest.mark.timeout(120)
def test_with_compiling_switched_off_the_batch_runs_robot_by_robot(tmp_path: Path) -> None:
    """RBFBOT_JIT=0: the laws' equations are plain Python, so the lanes kernel (which
    inlines them) is off too: auto runs serial and says why, jit is a usage error."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "RBFBOT_JIT": "0"}
    argv = [sys.executable, "-m", "firmware_py.cli.main", "batch", "lemniscate_short", "-n",
            "2", "--duration", "0.05"]
    auto = subprocess.run(argv, capture_output=True, text=True, timeout=100, env=env,
                          cwd=tmp_path)
    assert auto.returncode == 0, auto.stderr
    assert "(serial: compiling is switched off (RBFBOT_JIT=0)" in auto.stdout
    jit_run = subprocess.run([*argv, "--engine", "jit"], capture_output=True, text=True,
                             timeout=100, env=env, cwd=tmp_path)
    assert jit_run.returncode == 2
    assert "RBFBOT_JIT=0" in jit_run.stderr and "Traceback" not in jit_run.stderr
