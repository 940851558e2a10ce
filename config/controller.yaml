# Parameters of the controller node (ros2 run nnftsmc_ros controller --ros-args
# --params-file config/controller.yaml).  The gains mirror
# nnftsmc_ros.control.controllers.DEFAULT_GAINS (test/test_ros_config.py checks it).
controller:
  ros__parameters:
    scenario_file: ''          # empty: the packaged config/scenarios/paper_default.yaml
    control_law: nnftsmc       # tsmc | ntsmc | rbf_smc | nnftsmc | ddpg_nnftsmc | tde_nnftsmc
    checkpoint: ''             # ddpg_nnftsmc compensator (npz); empty: none, a = 0
    learn_online: false        # ddpg_nnftsmc: live learning with the trainer (needs checkpoint)
    transitions_every: 100     # learn_online: ticks per transition batch
    exploration_sigma: 0.05    # learn_online: exploration noise std (normalised action)
    saturation: ''             # ddpg_nnftsmc / tde_nnftsmc at the effort limits: clamp | scale | allocate; empty: the arm's default
    max_state_age: 0.0         # s; reject older states by the node clock (0: off)
    fault_torque: 10000.0      # N m; |tau| above it (or non-finite) latches a fault: zero torque until ~/reset
    max_loop_delay: 2.0        # periods; median command delay (state effort) at which a = 0 (0: never)
    diagnostics_period: 1.0    # s between two /diagnostics messages (steady clock); 0: none
    publish_reference: true
    publish_state: true        # ~/state diagnostics
    qos_depth: 1
    done_topic: arm_sim/done
    record_file: ''            # npz of the episode, written at the end of the run
    exit_on_done: false
    warn_period: 1.0           # s between two warnings of a kind
    executor: events           # events | single
    reuse_messages: true       # one preallocated message per topic
    publisher_depth: 0         # history depth of the publishers; 0: qos_depth (bags: 1000)
    realtime_priority: 0       # SCHED_FIFO priority of all threads (root); 0: off
    gc_disable: false          # gc off while running, a young collection every 1 s
    # cpu_affinity: [1]        # CPUs of this process (default: all)
    use_sim_time: false
    # Trajectories and a real driver (doc/trajectories.md).
    mode: ticks                # ticks: arm_sim's states (stamps k dt) | driver: any driver's
    hold_first_position: false  # ticks: hold the first state's position until a trajectory
    # joint_names: [shoulder, elbow]  # the driven joints (default: the model's)
    allow_partial_joints_goal: false
    path_tolerance: 0.0        # rad; |q - q_d| above it aborts a trajectory and holds (0: off)
    trajectory_rate: 50.0      # trajectories/s on average (bursts of 10); more are refused
    min_period: 0.25           # driver: periods of dt; a state sooner is refused
    max_period: 10.0           # driver: periods of dt; a state later is refused unless the next follows
    controller_state_every: 10  # ticks between two ~/controller_state messages; 0: none
    tsmc:
      beta: 0.9
      q_over_p: 0.75
      switching_gain: 1.2
      kd: 160.0
      e1_floor: 0.001
    ntsmc:
      beta: 0.9
      p_over_q: 1.1
      switching_gain: 2.0
      kd: 160.0
    rbf_smc:
      lambda: 5.0
      adaptation_gain: 10.0
      robust_gain: 0.1
      kv: 50.0
      nodes: 7
      center_range: 1.5
      width: 10.0
    nnftsmc:
      alpha: 10.0
      beta: 10.0
      gamma: 2.272727272727273
      eta: 1.9090909090909092
      kd: 160.0
      Lambda: 2.0
      epsilon: 0.1
      switching_boundary: 0.0
      e2_boundary: 0.0
    ddpg_nnftsmc:
      alpha: 10.0
      beta: 10.0
      gamma: 2.272727272727273
      eta: 1.9090909090909092
      kd: 160.0
      Lambda: 0.0
      epsilon: 0.0
      switching_boundary: 0.0
      e2_boundary: 0.05
    tde_nnftsmc:
      alpha: 10.0
      beta: 10.0
      gamma: 2.272727272727273
      eta: 1.9090909090909092
      kd: 160.0
      Lambda: 0.0
      epsilon: 0.0
      switching_boundary: 0.0
      e2_boundary: 0.05
      kv: [400.0, 200.0]        # N m s/rad per joint (a number: every joint)
      lambda_small: 25.0
      lambda_large: 1.5
      e_corner: 0.01
      a_max: [400.0, 200.0]     # N m per joint (a number: every joint)
