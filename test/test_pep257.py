# Copyright 2015 Open Source Robotics Foundation, Inc.
# Licensed under the Apache License, Version 2.0 (from the ros2 pkg create template).
"""
The ament pep257 check of the package's docstrings is made by ``test_flake8.py``.

flake8-docstrings runs pydocstyle there under ``docstring-convention = all`` with ament's
ignores (``linter_config.py``): the codes ament_pep257's 'ament' convention checks, in the
same files, in one pass instead of two.  This module checks that the two selections are the
same, and that both linters find the same errors in a probe file.
"""

from ament_flake8.main import main_with_errors
from ament_pep257 import main as ament_pep257_main
from linter_config import ignored_codes, write_flake8_config
from pydocstyle.violations import all_errors
import pytest

pytestmark = pytest.mark.unit

PROBE = '''"""Probe module."""


def sections(x):
    """Do a thing.

    Returns
    -------
    nothing
    """
    return x


def mood():
    """returns nothing"""


class Thing:
    """A thing."""

    def method(self):
        """
        Return one.

        Args:
            nothing: none
        """
        return 1
'''


def test_flake8_checks_the_docstring_codes_of_ament_pep257(tmp_path):
    """flake8's docstring codes (test_flake8) are ament_pep257's: all but its ignores."""
    checked = {code for code in all_errors if code not in ignored_codes(
        write_flake8_config(tmp_path))}
    assert checked == all_errors - set(ament_pep257_main._ament_ignore)
    assert {'D213', 'D400', 'D401', 'D413', 'D415'} <= checked


@pytest.mark.linter
@pytest.mark.pep257
def test_flake8_finds_what_ament_pep257_finds(tmp_path):
    """A probe file's docstring errors: the same (line, code) pairs from both linters."""
    probe = tmp_path / 'probe.py'
    probe.write_text(PROBE)
    rc, errors = main_with_errors(argv=['--config', write_flake8_config(tmp_path),
                                        str(probe)])
    flake8_found = {(int(e.split(':')[1]), e.split(': ')[1].split()[0]) for e in errors}
    report = ament_pep257_main.generate_pep257_report(
        [str(probe)], [], ','.join(ament_pep257_main._ament_ignore), '', 'ament', '', '')
    pep257_found = {(e['linenumber'], e['category']) for _, file_errors in report
                    for e in file_errors}
    assert rc == 1 and {code for _, code in pep257_found} >= {'D213', 'D401', 'D413'}
    assert flake8_found == pep257_found, (errors, report)
