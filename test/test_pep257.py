# Copyright 2015 Open Source Robotics Foundation, Inc.
# Licensed under the Apache License, Version 2.0 (from the ros2 pkg create template).
"""The ament pep257 linter over the package."""

from ament_pep257.main import main
import pytest

pytestmark = pytest.mark.unit


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    """Check the docstrings against the ament pep257 configuration."""
    # '.' holds test/; colcon's build, install and log folders hold copies: not checked twice.
    rc = main(argv=['.', '--exclude', 'build', 'install', 'log'])
    assert rc == 0, 'Found code style errors / warnings'
