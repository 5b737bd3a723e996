"""The lean hot path allocates nothing per cycle (issue 12, item 1).

tracemalloc sees every block Python takes from the allocator; the floats and small tuples
of a step come from CPython's free lists and do not show. After a warm-up, the RBF law
(eq. 12, 22), a whole control step (Kanayama + RBF), the control cycle around it (odometry,
reference), the plant (RK4 on eq. 7-10) and its encoders are run 2000 and 20000 times:
what stays allocated must not grow with the number of steps, and the peak may exceed an
empty loop's by less than ``PEAK_BUDGET_B`` (a few floats). The check has teeth: the same
loop over a numpy step shows its temporaries.
"""

from __future__ import annotations

import numpy as np
from alloc_probe import PEAK_BUDGET_B, assert_no_per_cycle_allocation, traced

from firmware_py.control.cycle import ControlCycle
from firmware_py.control.rbf_torque import RbfConfig, RbfTorqueController
from firmware_py.control.references import Reference, ReferenceSpec, RefSample
from firmware_py.control.stack import ControllerConfig, ControlStack
from firmware_py.core.robot import RobotParams
from hal.interface import WheelFeedback
from sim_target.physics.encoder import EncoderSpec
from sim_target.physics.events import EventSpec
from sim_target.physics.plant import Plant

P = RobotParams()


def test_rbf_step_allocates_nothing() -> None:
    for cfg in (RbfConfig(), RbfConfig(sigma=0.1, weight_bound=0.5),
                RbfConfig(gain_adapt=False), RbfConfig(gain_gate_v_m_s=0.0,
                                                       gain_gate_w_rad_s=0.0)):
        ctrl = RbfTorqueController(cfg, P)
        state = [0.0]

        def step(ctrl: RbfTorqueController = ctrl, state: list[float] = state) -> None:
            state[0] += 1e-3
            ctrl.update(0.2, 0.1 + state[0], 0.25, 0.05, 0.01, 0.0, 1e-3)

        assert_no_per_cycle_allocation(step)


def test_plant_step_and_encoders_allocate_nothing() -> None:
    events = (EventSpec(at_s=0.2, kind="force", duration_s=0.5, magnitude_n=3.0),
              EventSpec(at_s=0.1, kind="wheel_torque", duration_s=5.0, right_nm=0.1))
    plant = Plant(P, events=events, velocity=(0.2, 0.5),
                  encoder=EncoderSpec(vel_noise_turns_s=0.01, vel_filter_tau_s=0.005))

    def step() -> None:
        plant.step(0.3, -0.2, 1e-3)
        plant.read_encoders(1e-3)

    def advance() -> None:  # the in-process drives' sync: one compiled call
        plant.advance(0.3, -0.2, 1e-3)

    assert_no_per_cycle_allocation(step)
    assert_no_per_cycle_allocation(advance)


def test_the_check_sees_numpy_temporaries() -> None:
    """The same measurement on a numpy form of phi(X) sees its arrays."""
    centres = np.array(RbfConfig().centres)
    x = np.zeros(2)

    def numpy_features() -> None:
        np.exp(np.sum(((x - centres) * 2.0) ** 2, axis=1) * -0.5)

    _, empty_peak = traced(lambda: None, 500)
    _, peak = traced(numpy_features, 500)
    assert peak - empty_peak >= PEAK_BUDGET_B


def test_control_stack_step_allocates_nothing() -> None:
    """One whole control step (Kanayama, limits, X_d' filters, RBF law, guard)."""
    ref = Reference(ReferenceSpec(kind="lemniscate", amplitude_m=1.5))
    rs = ref.sample(3.0, RefSample())
    stack = ControlStack(ControllerConfig(), P, P)

    def step() -> None:
        stack.step(1.0, 3.0, 0.5, 0.2, 0.1, rs, 1e-3)

    assert_no_per_cycle_allocation(step)


def test_control_cycle_allocates_nothing() -> None:
    """A whole period of the control cycle: one fused call (odometry, reference, the
    stack) by step(), and observe() + act() as the daemon calls them."""
    cycle = ControlCycle(ControlStack(ControllerConfig(), P, P), (1.0, 3.0, 0.5),
                         ReferenceSpec(kind="lemniscate", amplitude_m=1.5))
    fb = (WheelFeedback(0.0, 0.5), WheelFeedback(0.0, 0.45))
    state = [0.0]

    def step() -> None:
        t = state[0] = state[0] + 1e-3
        cycle.step(0.5 * t, 0.45 * t, 0.5, 0.45, t, 1e-3)

    def observe_act() -> None:
        t = state[0] = state[0] + 1e-3
        fb[0].pos_turns, fb[1].pos_turns = 0.5 * t, 0.45 * t
        cycle.observe(fb, t)
        cycle.act(1e-3)

    assert_no_per_cycle_allocation(step)
    assert_no_per_cycle_allocation(observe_act)
