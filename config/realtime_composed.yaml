# Real-time overlay for pantograph_composed: the loop closed in the process, each period integrated
# after the controller answered its state (one period, as lockstep). It holds the gains of the tuning
# procedure for that loop delay, and the controller's real-time options. Use after
# config/pantograph.yaml (a second --params-file; later files win), e.g.
#   python -m pantograph_control.nodes.composed --ros-args --params-file config/pantograph.yaml \
#       --params-file config/realtime_composed.yaml
# Generated, do not edit by hand (docs/tuning.md, "Real time: a loop with delay"), by
#   python -m pantograph_control.tools.tuning --delay-from bench/results/realtime.json --delay-variant composed --delay-statistic median_ms --layout composed --write-overlay config/realtime_composed.yaml  # state -> command median 0.393 ms
# The lockstep gains (loop delay 1) and the active controller type stay in config/pantograph.yaml.
# Real time: physics at 1 kHz, the cheapest converged rate; the solver stops at a residual of 1e-7 (1e-9
# in lockstep and the study; docs/real_plant.md); each joint state is answered at its arrival;
# design_delay_periods: the loop delay d = 1 these gains were designed for [periods]; the monitor topics
# at 100 Hz; clock_spin_s: the plant clock's hybrid sleep (one process, a core to spare).
/**:
  ros__parameters:
    rates:
      physics_hz: 1000.0
    plant:
      solver_residual_threshold: 1.0e-07
    realtime:
      trigger: state
      design_delay_periods: 1
    monitor_decimation: 10
    clock_spin_s: 0.00015
    controller:
      ipid:
        K: [38883.2, 24521.600000000002, 15651.199999999999]
        Kp: [78.0, 78.0, 78.0]
        Ki: [1728.0, 1728.0, 1728.0]
        gamma: 0.05
        integral_limit_N: 1500.0
      ffopid:
        K: [38883.2, 24521.600000000002, 15651.199999999999]
        Kp: [78.0, 78.0, 78.0]
        Ki: [1728.0, 1728.0, 1728.0]
        gamma: 0.05
        integral_limit_N: 1500.0
      nric:
        K: [38883.2, 24521.600000000002, 15651.199999999999]
        Kp: [78.0, 78.0, 78.0]
        Ki: [1728.0, 1728.0, 1728.0]
        gamma: 0.05
        integral_limit_N: 1500.0
        k1: [96.0, 96.0, 96.0]
        k2: [2304.0, 2304.0, 2304.0]
