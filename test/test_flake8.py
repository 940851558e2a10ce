# Copyright 2017 Open Source Robotics Foundation, Inc.
# Licensed under the Apache License, Version 2.0 (from the ros2 pkg create template).
"""The ament flake8 linter over the package."""

from ament_flake8.main import main_with_errors
import pytest

pytestmark = pytest.mark.unit


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    """Check the code against the ament flake8 configuration."""
    # colcon's build, install and log folders hold copies of the package: not checked twice.
    rc, errors = main_with_errors(argv=['--exclude', 'build', 'install', 'log'])
    assert rc == 0, 'Found %d code style errors / warnings:\n' % len(errors) + \
        '\n'.join(errors)
