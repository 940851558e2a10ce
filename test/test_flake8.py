# Copyright 2017 Open Source Robotics Foundation, Inc.
# Licensed under the Apache License, Version 2.0 (from the ros2 pkg create template).
"""The ament flake8 linter over the package, docstrings included (``linter_config.py``)."""

from ament_flake8.main import main_with_errors
from linter_config import write_flake8_config
import pytest

pytestmark = pytest.mark.unit


@pytest.mark.flake8
@pytest.mark.linter
@pytest.mark.pep257
def test_flake8(tmp_path):
    """Check the code against the ament flake8 configuration and ament_pep257's codes."""
    # colcon's build, install and log folders hold copies of the package: not checked twice.
    rc, errors = main_with_errors(argv=['--config', write_flake8_config(tmp_path),
                                        '--exclude', 'build', 'install', 'log'])
    assert rc == 0, 'Found %d code style errors / warnings:\n' % len(errors) + \
        '\n'.join(errors)
