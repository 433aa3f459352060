# Real-time overlay for three processes: a command acts from the first plant tick after it arrived over
# DDS. It holds the gains of the tuning procedure for that loop delay, and the controller's real-time
# options. Use after config/pantograph.yaml (a second --params-file; later files win), e.g.
#   python -m pantograph_control.nodes.controller_node --ros-args --params-file config/pantograph.yaml \
#       --params-file config/realtime_250hz.yaml
# Generated, do not edit by hand (docs/tuning.md, "Real time: a loop with delay"), by
#   python -m pantograph_control.tools.tuning --loop-delay-periods 2 --observer kalman --control-hz 250 --layout processes --write-overlay config/realtime_250hz.yaml
# The lockstep gains (loop delay 1) and the active controller type stay in config/pantograph.yaml.
# Real time: the control rate is lowered for a machine that cannot hold 1 kHz (pantograph_launch
# --check); physics at 1 kHz, the cheapest converged rate; the solver stops at a residual of 1e-7 (1e-9
# in lockstep and the study; docs/real_plant.md); each joint state is answered at its arrival;
# design_delay_periods: the loop delay d = 2 these gains were designed for [periods]; the monitor topics
# at 25 Hz.
/**:
  ros__parameters:
    rates:
      control_hz: 250.0
      physics_hz: 1000.0
    plant:
      solver_residual_threshold: 1.0e-07
    realtime:
      trigger: state
      design_delay_periods: 2
    monitor_decimation: 10
    controller:
      ipid:
        K: [11589.56, 7206.280000000001, 4498.96]
        Kp: [23.743686006825936, 23.743686006825936, 23.743686006825936]
        Ki: [160.0518771331058, 160.0518771331058, 160.0518771331058]
        gamma: 0.05
        integral_limit_N: 1500.0
      ffopid:
        K: [11589.56, 7206.280000000001, 4498.96]
        Kp: [23.743686006825936, 23.743686006825936, 23.743686006825936]
        Ki: [160.0518771331058, 160.0518771331058, 160.0518771331058]
        gamma: 0.05
        integral_limit_N: 1500.0
      nric:
        K: [11589.56, 7206.280000000001, 4498.96]
        Kp: [23.743686006825936, 23.743686006825936, 23.743686006825936]
        Ki: [160.0518771331058, 160.0518771331058, 160.0518771331058]
        gamma: 0.05
        integral_limit_N: 1500.0
        k1: [29.2, 29.2, 29.2]
        k2: [213.16, 213.16, 213.16]
