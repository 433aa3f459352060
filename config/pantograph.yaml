# pantograph_control: the single source of truth for geometry, masses, gains, rates and trajectories.
#
# Written in the ROS 2 parameter-file format, so that the same file is given to every node with
#   ros2 run pantograph_control controller_node --ros-args --params-file config/pantograph.yaml
# and read by the core with pantograph_control.settings.load_settings(). Nested keys become dotted
# parameter names (geometry.a_m). Write every float with a decimal point: ROS types a YAML 100 as an
# integer and refuses to set it later as a double.
# Units are in the key names (_m, _kg, _hz, _N, _s); gains are per axis (x, y, z) of slider space.
/**:
  ros__parameters:
    # ---- geometry (paper section 3; design notes) -------------------------------------------
    geometry:
      a_m: 0.1                  # AC = BC = DF
      b_m: 0.475                # CD = BF = FE
      max_reach_ratio: 0.95     # workspace: |AB| <= 0.95 * 2a (stretched singularity at 2a)
      min_plane_radius_m: 0.02  # workspace: sqrt(xa^2 + za^2) >= 0.02 m (phi undefined at 0)

    # ---- nominal plant (paper section 5) -----------------------------------------------------
    nominal:
      mass_source: "table1"     # "table1": the paper's Table 1; "mechanism": lump the links below
      table1: {A_kg: 2.6889, A1_kg: 1.232, B_kg: 1.4683, D_kg: 5.2628, E_kg: 2.886}

    payload_kg: 0.0             # payload lumped at E, 0 to 4 kg

    rates:
      control_hz: 1000.0
      physics_hz: 2000.0        # integer multiple of control_hz; PyBullet plant errors change < 0.5% when doubled (docs/real_plant.md)

    actuators:
      force_limit_N: [1500.0, 1500.0, 1500.0]

    # ---- controllers (paper section 6; docs/controllers.md) -----------------------------------
    # u = ff + (K + 1/gamma^2)(edot + Kp e + Ki int e), per slider axis (x, y, z). Units: K [N s/m],
    # Kp [1/s], Ki [1/s^2], gamma [sqrt(m/(N s))], k1 [1/s], k2 [1/s^2]. Choi's conditions: all > 0,
    # Kp^2 > 2 Ki. All three are tuned by the same procedure, controllers.gains.choi_gains():
    # closed-loop poles (s + 150)(s + 25)^2 rad/s on the home-pose masses (190.6, 125.1, 87.4) kg,
    # gamma = 0.05 (1/gamma^2 = 400 N s/m), NRIC internal loop (s + 25)^2. Each controller keeps its
    # own copy so that it can be retuned live: ros2 param set /pantograph/controller_node controller.ffopid.Kp "[...]"
    controller:
      type: "ffopid"            # active controller: "ipid", "ffopid" or "nric"
      ipid:
        K: [37720.0, 24620.0, 17080.0]
        Kp: [40.625, 40.625, 40.625]
        Ki: [468.75, 468.75, 468.75]
        gamma: 0.05
        integral_limit_N: 1500.0  # clamp on |Kd Ki int e| per axis; IPID's integral carries gravity
      ffopid:
        K: [37720.0, 24620.0, 17080.0]
        Kp: [40.625, 40.625, 40.625]
        Ki: [468.75, 468.75, 468.75]
        gamma: 0.05
        integral_limit_N: 1500.0
      nric:
        K: [37720.0, 24620.0, 17080.0]
        Kp: [40.625, 40.625, 40.625]
        Ki: [468.75, 468.75, 468.75]
        gamma: 0.05
        integral_limit_N: 1500.0
        k1: [50.0, 50.0, 50.0]    # internal loop qdd_N = qdd_D + k1 edot_DN + k2 e_DN; stable at rate f
        k2: [625.0, 625.0, 625.0] # iff k1 < 2 f and k2 < 2 k1 f (ZOH-exact internal integration)

    # ---- velocity estimation (pantograph_control/estimation.py) -------------------------------
    # "measured": use the plant's velocity; "difference": (q_k - q_k-1)/T, the naive baseline;
    # "kalman": steady-state Kalman filter on positions, predicted with the desired acceleration.
    estimator:
      type: "measured"
      position_noise_variance_m2: 1.0e-9        # the paper's noise case (sigma = 3.2e-5 m)
      acceleration_noise_variance_m2_s4: 10.0   # unmodelled acceleration per sample; larger = faster, noisier
      use_acceleration_hint: true               # predict with qdd_D: removes the lag on the trajectory

    # ---- trajectories (paper section 7; docs/trajectories.md) --------------------------------
    # All points are end-effector positions E (x, y, z) [m]; the slider set-points are E / (5.75, -4.75, -4.75).
    # Home E = (0.855, -0.0145, 0.0) is the paper's Table 2 start, p = (0.1487, 0.0031, 0.0) m.
    # Every trajectory is rest-to-rest and is refused at construction if it leaves the workspace.
    trajectories:
      start_time_s: 0.0         # motion begins at this time; the start point is held at rest before it
      quintic:                  # eq. (46)-(47): rest-to-rest point-to-point move
        start_m: [0.855, -0.0145, 0.0]
        goal_m: [0.95, -0.11, 0.1]      # slider move (+16.5, +20.1, -21.1) mm; max |p| = 0.168 m
        duration_s: 0.5
        repetitions: 1          # strokes, alternating start->goal, goal->start
      sine_2:                   # E_i = c_i + w(t) sum_k A_ik sin(omega_k t), omega_k = max_frequency * ratio_k
        max_frequency_rad_s: 2.0
        frequency_ratios: [1.0, 0.5, 0.25]
        center_m: [0.855, -0.0145, 0.0]
        amplitude_x_m: [0.03, 0.03, 0.02]   # E [m] per component k (omega, omega/2, omega/4); sum 0.08 m = 13.9 mm slider
        amplitude_y_m: [0.03, 0.03, 0.02]
        amplitude_z_m: [0.04, 0.04, 0.03]
        ramp_s: 0.5             # quintic envelope ramp up at the start and down at the end
        duration_s: 4.5         # > ramps + one period (pi s) of the 2 rad/s component
      sine_6:
        max_frequency_rad_s: 6.0
        frequency_ratios: [1.0, 0.5, 0.25]
        center_m: [0.855, -0.0145, 0.0]
        amplitude_x_m: [0.03, 0.03, 0.02]
        amplitude_y_m: [0.03, 0.03, 0.02]
        amplitude_z_m: [0.04, 0.04, 0.03]
        ramp_s: 0.5
        duration_s: 3.0
      sine_20:
        max_frequency_rad_s: 20.0
        frequency_ratios: [1.0, 0.5, 0.25]
        center_m: [0.855, -0.0145, 0.0]
        amplitude_x_m: [0.03, 0.03, 0.02]
        amplitude_y_m: [0.03, 0.03, 0.02]
        amplitude_z_m: [0.04, 0.04, 0.03]
        ramp_s: 0.25
        duration_s: 2.0
      pick_and_place:           # 25 mm up (+y), 305 mm across (+z), 25 mm down, in 0.5 s
        start_m: [0.855, -0.0145, -0.1525]  # slider z spans +-32.1 mm around 0
        lift_m: 0.025
        stroke_m: 0.305
        duration_s: 0.5
        vertical_time_s: 0.15   # quintic lift over [0, 0.15] s and lowering over [0.35, 0.5] s
        horizontal_start_s: 0.05  # quintic move across over [0.05, 0.45] s: overlaps round the corners
        repetitions: 1          # strokes; even strokes retrace the path back to the pick point

    # ---- real plant: bodies of the PyBullet mechanism (pantograph_sim/mechanism.py) ----------
    # The paper gives no link masses; these are chosen so that its section-5 lumping rule
    # (pantograph_sim.mechanism.lump_masses) gives back Table 1 (see docs/real_plant.md).
    # Bars A-C-D and D-F-E include the rods of the orientation parallelograms.
    mechanism:
      slider_x_kg: 0.3683       # x slider, carries B
      slider_y_kg: 1.232        # vertical slider, point A1
      slider_z_kg: 0.42368      # horizontal z slider on the vertical one, point A
      yoke_A_kg: 0.1            # vertical-axis (phi) yoke at A
      yoke_B_kg: 0.1            # vertical-axis (phi) yoke at B
      link_ACD_kg: 4.0          # bar A-C-D, length a+b
      link_DFE_kg: 4.0          # bar D-F-E, length a+b
      link_BC_kg: 0.4           # bar B-C, length a
      link_BF_kg: 1.6           # bar B-F, length b
      rocker_D_kg: 0.56715      # parallelogram crossbar at D
      hinge_E_kg: 0.1           # in-plane hinge body at E
      platform_E_kg: 0.64687    # end-effector platform, payload excluded
      slider_x_size_m: [0.1, 0.04, 0.08]    # boxes (x, y, z) [m] for the inertias
      slider_y_size_m: [0.08, 0.1, 0.08]
      slider_z_size_m: [0.06, 0.06, 0.1]
      bar_section_m: [0.04, 0.03]            # bar cross-section: in-plane, normal to plane [m]
      joint_body_size_m: [0.04, 0.04, 0.04]  # yokes, rocker, hinge, platform [m]

    # ---- real plant: PyBullet solver and measurement (pantograph_sim/plant.py) ---------------
    # The physics step is rates.physics_hz; the slider force is held over each control period.
    plant:
      solver_iterations: 50         # numSolverIterations (results change < 1e-5 above 20)
      inner_iterations: 10          # numNonContactInnerIterations (5 left a 7e-5 m/s limit cycle at 8 kHz, 4 kg)
      erp: 0.9                      # error reduction of the loop closures (C, F, gears)
      constraint_max_force_N: 10000000.0  # closure maxForce; PyBullet's 500 N default saturates silently
      max_closure_error_m: 0.0001   # loop gap above 0.1 mm = diverged (typical: < 1e-6 m)
      noise_variance_m2: 0.0        # measured-position noise; the paper's noisy case uses 1e-9 m^2
      noise_seed: 0                 # noise generator seed, re-seeded at every reset
      staggered_correction: true    # second-order force hold and velocity timing (docs/real_plant.md)
