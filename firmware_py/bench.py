"""`make bench`: what one control step costs, against baselines run in the same process.

Prints microseconds per call (best of 5 repeats) and the ratio to the stable PD torque
law's full stack step, so figures compare across machines. Run: ``python -m firmware_py.bench``.
"""

from __future__ import annotations

import timeit

from firmware_py.controller import ControlStack
from firmware_py.references import Reference, RefSample
from firmware_py.scenario import load_scenario
from hal import odrive_can_codec as codec
from sim_target.plant import Plant


def _per_call_us(fn, n: int = 20000) -> float:
    return min(timeit.repeat(fn, number=n, repeat=5)) / n * 1e6


def main() -> int:
    res = load_scenario("lemniscate")
    ref = Reference(res.scenario.reference)
    rs = ref.sample(3.0, RefSample())
    rows: list[tuple[str, float]] = []
    for law in ("pd", "rbf", "ct"):
        stack = ControlStack(res.with_laws(law).controller, res.nominal, res.true_robot)
        state = {"k": 0}

        def step(stack=stack, state=state) -> None:
            state["k"] += 1
            stack.step(1.0, 3.0, 0.5, 0.2, 0.1, rs, 1e-3)

        rows.append((f"control step, {law} torque law (kanayama)", _per_call_us(step)))
    plant = Plant(res.true_robot, res.scenario.plant)
    rows.append(("plant step (RK4, 2 substeps)", _per_call_us(lambda: plant.step(0.1, 0.1, 1e-3))))
    rows.append(("reference sample (lemniscate)", _per_call_us(lambda: ref.sample(3.0, rs))))
    msg = codec.SetInputTorque(0.25)
    rows.append(("CAN encode Set_Input_Torque", _per_call_us(lambda: codec.encode(1, msg))))
    arb, data = codec.encode(1, codec.EncoderEstimates(1.5, 0.25))
    rows.append(("CAN decode Encoder_Estimates", _per_call_us(lambda: codec.decode(arb, data))))
    base = rows[0][1]
    print(f"{'what':48s} {'us/call':>9s} {'x pd step':>10s}")
    for name, us in rows:
        print(f"{name:48s} {us:9.2f} {us / base:10.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
