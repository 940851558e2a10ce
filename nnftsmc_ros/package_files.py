"""
Files the package ships (scenarios, the checkpoint, the doc figures), wherever it runs from.

The source tree (``<repo>/<parts>``) or the installed layout: ``colcon build`` / ``setup.py``
install ``data_files`` under ``<prefix>/share/nnftsmc_ros/`` while this module sits in
``<prefix>/lib/python3.X/site-packages/nnftsmc_ros/``.  No rclpy.
"""

import os

PACKAGE = 'nnftsmc_ros'
_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__))


def shipped_file_candidates(*parts):
    """Return where a shipped file ``parts`` may be: the source tree, then share/."""
    return [os.path.join(_PACKAGE_DIR, '..', *parts),
            os.path.join(_PACKAGE_DIR, '..', '..', '..', '..', 'share', PACKAGE, *parts)]


def find_shipped_file(*parts):
    """Return the absolute path of the first candidate that is a file, or None."""
    for path in shipped_file_candidates(*parts):
        if os.path.isfile(path):
            return os.path.abspath(path)
    return None
