# Parameters of the trainer node (ros2 run nnftsmc_ros trainer --ros-args
# --params-file config/trainer.yaml): the node's defaults (test/test_closed_loop_guard.py
# checks that every value here is the node's default), and what each does; doc/ddpg.md has
# the details ("The trainer node and the live loop", "The closed-loop guard").
trainer:
  ros__parameters:
    scenario_file: ''          # the arm trained for: this scenario's robot (empty: the paper arm)
    checkpoint_in: ''          # initial actors (npz), e.g. checkpoints/ddpg_compensator.npz; shipped: the arm's; empty: untrained
    checkpoint_out: ''         # the published actors, saved at every publication and on shutdown
    resume_newest: true        # a checkpoint_out newer than checkpoint_in is resumed from
    seed: 0
    threads: 1                 # torch threads
    buffer_size: 200000        # replay capacity per joint (transitions)
    batch_size: 256
    min_buffer: 1000           # transitions stored before training starts
    timer_period: 0.05         # s between two training bursts
    updates_per_timer: 10      # gradient steps (both agents) per burst
    publish_every: 200         # a guard check (and, if accepted, a publication) every n steps
    warm_updates: 3000         # supervised warm start on the hindsight u* (0: pure DDPG)
    logit_bound: 3.0
    critic_warmup: 1000        # DDPG steps with the actor frozen
    gamma: 0.9
    tau: 0.005
    actor_lr: 1.0e-05
    critic_lr: 0.001
    bc_weight: 20.0
    q_normalise: true
    grad_clip: 1.0
    policy_delay: 2
    target_noise: 0.02
    holdout_every: 10          # every n-th live transition goes to the held-out set
    holdout_size: 5000
    guard: bc                  # off | bc (held-out MSE to u*) | q | both | closed_loop (rollouts)
    guard_tolerance: 0.0       # relative slack: bc on the MSE, closed_loop on each joint's mean cost
    guard_rollback: true       # a rejected DDPG actor restarts from the published one
    # closed_loop only (cost per joint: E_s / 0.01 rad + E_v / 0.1 rad/s + TV / 1000 N m/s):
    guard_draws: 8             # guard scenarios drawn (seeded) from the training distribution
    guard_seed: 1000           # their seed: the same scenarios at every check and every run
    guard_scenarios: ['']      # scenario files added (cut to guard_window); [''] or []: none
    guard_window: 2.0          # s of each rollout, from the scenario's start
    guard_scenario_tolerance: 0.2   # no scenario and joint cost more than this much worse
    guard_metric_tolerance: 0.1     # on the guard_scenarios files: none of E_s, E_v, TV either
    guard_async: true          # rollouts in a worker process: ingestion goes on meanwhile
    bags: ['']                 # bags preloading the replay; [''] or []: none
    bags_scenario: ''          # scenario of the bagged runs (empty: paper_default)
    trainer_id: trainer
    diagnostics_period: 1.0    # s between two /diagnostics messages
    executor: single
    # weights_key_file: default $ROS_HOME/nnftsmc_ros/weights.key (created if missing)
