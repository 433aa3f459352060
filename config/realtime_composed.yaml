# Real-time overlay for pantograph_composed: the loop closed in the process, each period integrated
# after the controller answered its state (one period, as lockstep). It holds the gains of the tuning
# procedure for that loop delay, and the controller's real-time options. Use after
# config/pantograph.yaml (a second --params-file; later files win), e.g.
#   python -m pantograph_control.nodes.composed --ros-args --params-file config/pantograph.yaml \
#       --params-file config/realtime_composed.yaml
# Generated, do not edit by hand (docs/tuning.md, "Real time: a loop with delay"), by
#   python -m pantograph_control.tools.tuning --delay-from bench/results/realtime.json --delay-variant composed --delay-statistic median_ms --layout composed --write-overlay config/realtime_composed.yaml  # state -> command median 0.466 ms
# The lockstep gains (loop delay 1) and the active controller type stay in config/pantograph.yaml.
/**:
  ros__parameters:
    rates:
      # Real time: one physics step per 1 ms control period, the cheapest converged rate (errors within
      # 0.5 % of 2 kHz with the staggered correction; docs/real_plant.md). Lockstep keeps 2 kHz.
      physics_hz: 1000.0
    realtime:
      trigger: "state"           # answer each joint state at its arrival
      design_delay_periods: 1   # the loop delay these gains were designed for [periods]
    monitor_decimation: 10       # desired/actual end effector and tracking error at 100 Hz
    clock_spin_s: 0.00015        # the plant clock's hybrid sleep: one process, a core to spare
    controller:
      ipid:
        K: [34095.56, 21484.280000000002, 13694.96]
        Kp: [68.43122775800713, 68.43122775800713, 68.43122775800713]
        Ki: [1329.8331257414, 1329.8331257414, 1329.8331257414]
        gamma: 0.05
        integral_limit_N: 1500.0
      ffopid:
        K: [34095.56, 21484.280000000002, 13694.96]
        Kp: [68.43122775800713, 68.43122775800713, 68.43122775800713]
        Ki: [1329.8331257414, 1329.8331257414, 1329.8331257414]
        gamma: 0.05
        integral_limit_N: 1500.0
      nric:
        K: [34095.56, 21484.280000000002, 13694.96]
        Kp: [68.43122775800713, 68.43122775800713, 68.43122775800713]
        Ki: [1329.8331257414, 1329.8331257414, 1329.8331257414]
        gamma: 0.05
        integral_limit_N: 1500.0
        k1: [84.2, 84.2, 84.2]
        k2: [1772.41, 1772.41, 1772.41]
