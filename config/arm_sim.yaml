# Parameters of the arm_sim node (ros2 run nnftsmc_ros arm_sim --ros-args
# --params-file config/arm_sim.yaml).  Physical parameters, dt, duration, initial state and
# torque limit come from the scenario file.  Every value is checked (nnftsmc_ros/arm/
# sim_params.py): NaN, a wrong type or an out-of-range value stops the node with the reason.
arm_sim:
  ros__parameters:
    scenario_file: ''          # empty: the packaged config/scenarios/paper_default.yaml
    mode: lockstep             # lockstep | realtime
    torque_limit: 0.0          # N m, a number or [joint1, joint2]; 0: the scenario's (default [400, 200])
    command_timeout: 1.0       # s, (0, 3600]; lockstep: publish the unanswered state again after this
    watchdog_timeout: 0.05     # s, (0, 60]; realtime: no valid command for this long -> safe torque
    watchdog_torque: [0.0, 0.0]  # N m; the safe torque (torque off), also while a fault is latched
    realtime_loop: thread      # realtime: thread (sleeps to each period) | timer (rclpy timer)
    max_catch_up: 10           # realtime: most missed periods stepped at once after a late wake-up
    wait_for_controller: true  # start once a controller is connected
    # Start gate (default: none): also wait for these subscriptions before tick 0, entries
    # TOPIC:N (>= N subscriptions) or TOPIC@NODE (a subscription of node NODE); bringup
    # --record and run_ros_episode(bag_output=...) set it so the bag starts at tick 0.
    # start_requires_subscribers: ['/joint_states@recorder', '/reference@recorder']
    start_gate_settle: 0.25    # s; once the gate is met, wait this long more (DDS matching)
    start_gate_timeout: 0.0    # s; start anyway after this long (warning); 0: wait forever
    qos_depth: 1
    publisher_depth: 0         # history depth of /joint_states, /clock publishers; 0: qos_depth
    realtime_spin: 0.0         # s; realtime: busy-wait the last this much of each period
    realtime_priority: 0       # SCHED_FIFO priority of all threads (root); 0: off
    gc_disable: false          # gc off while running, a young collection every 1 s
    # cpu_affinity: [0]        # CPUs of this process (default: all)
    record_file: ''            # npz of the run, written at the end of the run
    exit_on_done: false
    warn_period: 1.0           # s between two warnings of a kind
    diagnostics_period: 1.0    # s; the arm_sim status on /diagnostics
    executor: events           # events | single
    reuse_messages: true       # one preallocated message per topic
    use_sim_time: false
