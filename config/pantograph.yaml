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
      physics_hz: 8000.0        # integer multiple of control_hz

    actuators:
      force_limit_N: [1500.0, 1500.0, 1500.0]
