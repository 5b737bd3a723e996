"""The batch kernel's parts: its array columns, its per-lane stages and the period
loop over a group of lanes (:mod:`firmware_py.sim.batch_jit` runs them)."""
