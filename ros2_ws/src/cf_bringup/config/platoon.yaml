# Bring-up parameters for the 'platoon' scenario (ROS 2 params file).
# '/**' is shared by every node: the bridge reads the scenario, controllers read dt,
# target_headway, model and the model parameters, the recorder reads all of it.
# No node reads sim time (every message carries its step's sim-time stamp), so none takes
# /clock: use_sim_time stays false. Parameters given on the launch command line (or with
# -p) win over these defaults.
/**:
  ros__parameters:
    scenario: platoon
    seed: 0
    steps: 3600
    dt: 0.1
    target_headway: 1.26
    num_controlled: 10
    initial_speed: 20.0
    leader_profile: bangbang
    leader_amplitude: 5.0
    leader_accel: 3.0
    model: idm
    idm:
      max_accel: 3.0
      comfortable_decel: 2.0
      min_gap: 2.0
# No node-specific section: in ROS 2 a node's own entries in a params file win over
# -p NAME:=VALUE (given as '/**'), so the bridge's mode, command_timeout_s, real_time_factor
# and attach_timeout_s keep their declared defaults here and -p or a launch argument sets them.
