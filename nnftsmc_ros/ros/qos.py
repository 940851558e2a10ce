"""QoS profiles of the graph's topics, and rosbag2's view of offered QoS."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def stream_qos(depth=1):
    """Return the QoS of the loop topics: reliable, volatile, keep last ``depth``."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(1, int(depth)),
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def latched_qos():
    """Return the QoS of a latched topic: reliable, transient local, keep last 1."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _duration_dict(duration) -> dict:
    ns = int(getattr(duration, 'nanoseconds', 0))
    if ns < 0:
        ns = 0
    return {'sec': ns // 10**9, 'nsec': ns % 10**9}


def qos_profile_dict(profile) -> dict:
    """Return an rclpy QoSProfile as a rosbag2 v9 offered-QoS dict (names in lower case)."""
    return {
        'history': profile.history.name.lower(),
        'depth': int(profile.depth),
        'reliability': profile.reliability.name.lower(),
        'durability': profile.durability.name.lower(),
        'deadline': _duration_dict(profile.deadline),
        'lifespan': _duration_dict(profile.lifespan),
        'liveliness': profile.liveliness.name.lower(),
        'liveliness_lease_duration': _duration_dict(profile.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(profile.avoid_ros_namespace_conventions),
    }


def subscription_qos(offered, depth: int) -> QoSProfile:
    """
    Return a subscription QoS that matches every offered publisher QoS.

    Reliable only if all publishers are reliable, transient local only if all are
    (rosbag2's adaptation); KEEP_LAST with ``depth`` messages.
    """
    reliable = bool(offered) and all(
        p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
    transient = bool(offered) and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=max(1, int(depth)),
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if transient
                    else DurabilityPolicy.VOLATILE))
