"""The recorder's close() and its flush timer never work in the bag writer at the same time."""

import threading

import pytest
from rclpy.parameter import Parameter
from rosbag_test_utils import RosHarness

pytestmark = pytest.mark.ros

ROS_HARNESS = RosHarness  # the conftest fixture ``ros`` spins in a thread


def test_close_from_another_thread_waits_for_a_flush_in_progress(ros, tmp_path):
    """
    close() called while the timer's flush is inside the writer waits until the flush is done.

    A test (or any caller) that spins the recorder in the background and closes it from its
    own thread used to run the writer's close beside a flush of the timer (this test fails on
    that code).  A replayed bag read back empty once in a full run
    (test_player::test_replay_is_recorded_identically); this race may explain it, not shown.
    """
    from nnftsmc_ros.nodes.recorder import Recorder
    recorder = Recorder(context=ros.context, parameter_overrides=[
        Parameter('output', value=str(tmp_path / 'bag')),
        Parameter('topics', value=['/close_lock_probe'])])
    writer = recorder._writer
    inside, release, flushed = threading.Event(), threading.Event(), []
    original = writer.maybe_flush

    def slow_flush(*args, **kwargs):
        inside.set()
        release.wait(30.0)
        flushed.append(writer._closed)  # the writer's state when the flush ran
        return original(*args, **kwargs)

    writer.maybe_flush = slow_flush
    flusher = threading.Thread(target=recorder._flush)
    flusher.start()
    try:
        assert inside.wait(30.0)
        closed = threading.Event()
        closer = threading.Thread(target=lambda: (recorder.close(), closed.set()))
        closer.start()
        # Without the lock the close ends at once; with it, it cannot end before the release.
        assert not closed.wait(0.5)
    finally:
        release.set()
        flusher.join(30.0)
    closer.join(30.0)
    assert closed.is_set() and flushed == [False]
    assert writer._closed
    recorder.destroy_node()
