"""Shared test set-up: every test run talks DDS only to itself, on this machine."""

import os

# A private DDS world per test run (see ../shared/notes/ros_on_pypi.md): localhost only, and
# a domain id of its own unless the caller (make test) already chose one.
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))
os.environ.setdefault('MPLBACKEND', 'Agg')
