# The daemon with the simulated plant inside it: no bus, always lockstep.
# rbfbot run --config inprocess   (then rbfbot monitor --config inprocess in another terminal)
scenario: lemniscate          # robot, controller, start pose, the plant and the reference
task: follow                  # follow | hold
rate_hz: 500
bus: ""                       # no bus file: the plant is coupled straight to the loop
transport: inprocess
weights_dir: out/inprocess/weights  # checkpoint store (relative to the current directory)
checkpoint_interval_s: 30
run_log: out/inprocess/runlog.f64   # full-rate log; "" = off
