# Real-time overlay for pantograph_composed: the loop closed in the process, each period integrated
# after the controller answered its state (one period, as lockstep). It holds the gains of the tuning
# procedure for that loop delay, and the controller's real-time options. Use after
# config/pantograph.yaml (a second --params-file; later files win), e.g.
#   python -m pantograph_control.nodes.composed --ros-args --params-file config/pantograph.yaml \
#       --params-file config/realtime_composed_250hz.yaml
# Generated, do not edit by hand (docs/tuning.md, "Real time: a loop with delay"), by
#   python -m pantograph_control.tools.tuning --loop-delay-periods 1 --control-hz 250 --layout composed --write-overlay config/realtime_composed_250hz.yaml
# The lockstep gains (loop delay 1) and the active controller type stay in config/pantograph.yaml.
# Real time: the control rate is lowered for a machine that cannot hold 1 kHz (pantograph_launch
# --check); physics at 1 kHz, the cheapest converged rate; the solver stops at a residual of 1e-7 (1e-9
# in lockstep and the study; docs/real_plant.md); each joint state is answered at its arrival;
# design_delay_periods: the loop delay d = 1 these gains were designed for [periods]; the monitor topics
# at 25 Hz; clock_spin_s: the plant clock's hybrid sleep (one process, a core to spare).
/**:
  ros__parameters:
    rates:
      control_hz: 250.0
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
        K: [21553.579999999998, 13527.54, 8570.279999999999]
        Kp: [43.55936626281454, 43.55936626281454, 43.55936626281454]
        Ki: [538.8473438956198, 538.8473438956198, 538.8473438956198]
        gamma: 0.05
        integral_limit_N: 1500.0
      ffopid:
        K: [21553.579999999998, 13527.54, 8570.279999999999]
        Kp: [43.55936626281454, 43.55936626281454, 43.55936626281454]
        Ki: [538.8473438956198, 538.8473438956198, 538.8473438956198]
        gamma: 0.05
        integral_limit_N: 1500.0
      nric:
        K: [21553.579999999998, 13527.54, 8570.279999999999]
        Kp: [43.55936626281454, 43.55936626281454, 43.55936626281454]
        Ki: [538.8473438956198, 538.8473438956198, 538.8473438956198]
        gamma: 0.05
        integral_limit_N: 1500.0
        k1: [53.6, 53.6, 53.6]
        k2: [718.24, 718.24, 718.24]
