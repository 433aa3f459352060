# Noise-free overlay: the gains of the tuning procedure for exact positions and the plant's velocity
# (the paper's Table 3 cases; the study's noise-free rows). Use after config/pantograph.yaml (a second
# --params-file; later files win). With position noise these gains saturate the actuators: the noisy
# design (bound (d) through the disturbance observer) stays in config/pantograph.yaml.
# Bounds: (b) sampling p <= 750.6 rad/s (active), (c) force and (d) noise void up to 1000 rad/s; p =
# 750, w = 125 rad/s. Generated, do not edit by hand (docs/tuning.md), by
#   python -m pantograph_control.tools.tuning --noise-free --write-noise-free-overlay config/noise_free.yaml
/**:
  ros__parameters:
    controller:
      ipid:
        K: [101900.0, 64500.00000000001, 41400.0]
        Kp: [203.125, 203.125, 203.125]
        Ki: [11718.75, 11718.75, 11718.75]
        gamma: 0.05
        integral_limit_N: 1500.0
      ffopid:
        K: [101900.0, 64500.00000000001, 41400.0]
        Kp: [203.125, 203.125, 203.125]
        Ki: [11718.75, 11718.75, 11718.75]
        gamma: 0.05
        integral_limit_N: 1500.0
      nric:
        K: [101900.0, 64500.00000000001, 41400.0]
        Kp: [203.125, 203.125, 203.125]
        Ki: [11718.75, 11718.75, 11718.75]
        gamma: 0.05
        integral_limit_N: 1500.0
        k1: [250.0, 250.0, 250.0]
        k2: [15625.0, 15625.0, 15625.0]
