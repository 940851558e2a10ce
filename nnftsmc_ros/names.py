"""
The names of the ROS graph, defined once: topics, services, joints, modes (no rclpy).

Every node, tool and test takes its names from here.  Topic names are the ones a node in the
root namespace uses; the arm graph's topics (joint states, commands, reference, clock, the
nodes' own) follow ROS naming, so a node started with ``--ros-args -r __ns:=/arm0`` would
resolve relative names inside its namespace.  This module imports nothing of the package:
the control laws' names (the controller's ``control_law`` values) live with the laws, in
:data:`nnftsmc_ros.control.controllers.LAW_NAMES`.
"""

#: Names of the arm's joints, in the order of every array on the topics.
JOINT_NAMES = ('joint1', 'joint2')

#: arm_sim -> controller: sensor_msgs/JointState, position rad, velocity rad/s, effort N m.
JOINT_STATES_TOPIC = '/joint_states'
#: controller -> arm_sim: std_msgs/Float64MultiArray [tau1, tau2] N m (ros2_control's
#: forward-command convention).
COMMANDS_TOPIC = '/effort_controller/commands'
#: controller: sensor_msgs/JointState of the reference q_d, dq_d.
REFERENCE_TOPIC = '/reference'
#: arm_sim: rosgraph_msgs/Clock, sim time.
CLOCK_TOPIC = '/clock'
#: controller: std_msgs/Float64MultiArray diagnostics of every tick (layout in the README).
CONTROLLER_STATE_TOPIC = '/controller/state'
#: arm_sim: std_msgs/Bool (latched), end of the run.
DONE_TOPIC = '/arm_sim/done'
#: arm_sim: std_msgs/Bool (latched), real time: the safe torque is applied.
WATCHDOG_TOPIC = '/arm_sim/watchdog'
#: controller (learn_online) -> trainer: batches of transition rows.
TRANSITIONS_TOPIC = '/ddpg/transitions'
#: trainer -> controllers: versioned flat actor weights (latched).
WEIGHTS_TOPIC = '/ddpg/actor_weights'
#: trainer: std_msgs/String JSON status.
TRAINER_STATUS_TOPIC = '/trainer/status'
#: Every node: diagnostic_msgs/DiagnosticArray, one DiagnosticStatus per node (~1 Hz).
DIAGNOSTICS_TOPIC = '/diagnostics'

#: The arm graph's names relative to the node's namespace, as arm_sim and the controller
#: create them: in the root namespace they are the absolute ones above; started with
#: ``--ros-args -r __ns:=/arm0`` they become ``/arm0/joint_states``, ... (a fleet of arms,
#: ``tools/fleet.py``).  The learning topics stay global (one trainer for every arm).
JOINT_STATES_NAME = JOINT_STATES_TOPIC.lstrip('/')
COMMANDS_NAME = COMMANDS_TOPIC.lstrip('/')
REFERENCE_NAME = REFERENCE_TOPIC.lstrip('/')
CLOCK_NAME = CLOCK_TOPIC.lstrip('/')
DONE_NAME = DONE_TOPIC.lstrip('/')


def in_namespace(topic, namespace):
    """Return the absolute name of arm-graph ``topic`` for a node in ``namespace``."""
    namespace = '/' + str(namespace).strip('/')
    return (namespace.rstrip('/') + '/' + topic.lstrip('/')) if namespace != '/' else (
        '/' + topic.lstrip('/'))


#: The topics of one controlled arm, as the runners record them.
GRAPH_TOPICS = (JOINT_STATES_TOPIC, COMMANDS_TOPIC, REFERENCE_TOPIC, CLOCK_TOPIC,
                CONTROLLER_STATE_TOPIC, DONE_TOPIC, TRANSITIONS_TOPIC, WEIGHTS_TOPIC)
#: The loop topics a recorder must be subscribed to before arm_sim's tick 0 (its start gate,
#: with ``bringup --record`` and the runners' bags), so that a bag holds every message from
#: tick 0; the controller's ones only when it publishes them, TRANSITIONS_TOPIC too with
#: ``learn_online`` (``harness.launch.record_gate``).
RECORD_GATE = (JOINT_STATES_TOPIC, CLOCK_TOPIC, COMMANDS_TOPIC, REFERENCE_TOPIC,
               CONTROLLER_STATE_TOPIC)

#: Private (``~/``) names: the nodes' state topic and reset services.
STATE_TOPIC_PRIVATE = '~/state'
RESET_SERVICE_PRIVATE = '~/reset'

#: controller: trajectory_msgs/JointTrajectory in, joint_trajectory_controller's topic name
#: relative to the node (``/controller/joint_trajectory``; doc/trajectories.md).
JOINT_TRAJECTORY_PRIVATE = '~/joint_trajectory'
#: controller: its progress as JTC's state topic, a trajectory_msgs/JointTrajectory whose
#: points are :data:`CONTROLLER_STATE_POINTS` (control_msgs is not among the wheels).
CONTROLLER_STATE_PRIVATE = '~/controller_state'
#: The points of ``~/controller_state``, in order (JTC's JointTrajectoryControllerState
#: fields): q_d, dq_d, ddq_d; q, dq; q_d - q, dq_d - dq; the torque (effort, N m).
CONTROLLER_STATE_POINTS = ('reference', 'feedback', 'error', 'output')
#: The absolute names for the controller in the root namespace.
JOINT_TRAJECTORY_TOPIC = '/controller/joint_trajectory'
CONTROLLER_STATE_TRAJECTORY_TOPIC = '/controller/controller_state'
#: The controller's ``mode`` parameter: arm_sim's ticks (stamps k dt), or any driver's states.
CONTROLLER_MODES = ('ticks', 'driver')

#: The node names as they run.
ARM_SIM_NODE = 'arm_sim'
CONTROLLER_NODE = 'controller'
TRAINER_NODE = 'trainer'
RECORDER_NODE = 'recorder'
PLAYER_NODE = 'player'
FOXGLOVE_NODE = 'foxglove_bridge'

#: arm_sim's ``mode`` parameter: publish-wait-integrate, or a 1/dt wall-clock loop.
MODES = ('lockstep', 'realtime')
#: Executors a node's ``executor`` parameter may name.
EXECUTORS = ('events', 'single')
#: The trainer's guard variants.
GUARDS = ('off', 'bc', 'q', 'both', 'closed_loop')

#: arm_sim's DiagnosticStatus name.
ARM_SIM_DIAGNOSTIC_NAME = 'arm_sim'

__all__ = [name for name in dir() if name.isupper()]
