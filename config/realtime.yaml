# Real-time overlay for three processes: a command acts from the first plant tick after it arrived over
# DDS. It holds the gains of the tuning procedure for that loop delay, and the controller's real-time
# options. Use after config/pantograph.yaml (a second --params-file; later files win), e.g.
#   python -m pantograph_control.nodes.controller_node --ros-args --params-file config/pantograph.yaml \
#       --params-file config/realtime.yaml
# Generated, do not edit by hand (docs/tuning.md, "Real time: a loop with delay"), by
#   python -m pantograph_control.tools.tuning --loop-delay-periods 8 --observer kalman --layout processes --write-overlay config/realtime.yaml
# The lockstep gains (loop delay 1) and the active controller type stay in config/pantograph.yaml.
# Real time: physics at 1 kHz, the cheapest converged rate; the solver stops at a residual of 1e-7 (1e-9
# in lockstep and the study; docs/real_plant.md); each joint state is answered at its arrival;
# design_delay_periods: the loop delay d = 8 these gains were designed for [periods]; the monitor topics
# at 100 Hz.
/**:
  ros__parameters:
    rates:
      physics_hz: 1000.0
    plant:
      solver_residual_threshold: 1.0e-07
    realtime:
      trigger: state
      design_delay_periods: 8
    monitor_decimation: 10
    controller:
      ipid:
        K: [9543.56, 5908.280000000001, 3662.96]
        Kp: [19.68117283950617, 19.68117283950617, 19.68117283950617]
        Ki: [109.95812757201644, 109.95812757201644, 109.95812757201644]
        gamma: 0.05
        integral_limit_N: 1500.0
      ffopid:
        K: [9543.56, 5908.280000000001, 3662.96]
        Kp: [19.68117283950617, 19.68117283950617, 19.68117283950617]
        Ki: [109.95812757201644, 109.95812757201644, 109.95812757201644]
        gamma: 0.05
        integral_limit_N: 1500.0
      nric:
        K: [9543.56, 5908.280000000001, 3662.96]
        Kp: [19.68117283950617, 19.68117283950617, 19.68117283950617]
        Ki: [109.95812757201644, 109.95812757201644, 109.95812757201644]
        gamma: 0.05
        integral_limit_N: 1500.0
        k1: [24.2, 24.2, 24.2]
        k2: [146.41, 146.41, 146.41]
