"""
The flake8 configuration of the linter tests: ament's, with pydocstyle's every code.

ament_flake8's configuration runs flake8-docstrings (pydocstyle) under its default 'pep257'
convention, a subset of what ament_pep257 checks (its 'ament' convention: every code but
D100-D107, D203, D212, D404; D213 and D405-D418 among them).  Both linters then parsed every
docstring of the package.  With ``docstring-convention = all`` flake8 checks every code but
the configuration's ignores, which hold exactly ament_pep257's: one pass checks both
(``test_pep257.py`` checks that the two selections are the same).
"""

import configparser
import os

from ament_flake8 import main as ament_flake8_main

#: ament_flake8's own configuration file (the one ``main_with_errors`` uses by default).
AMENT_CONFIG = os.path.join(os.path.dirname(ament_flake8_main.__file__), 'configuration',
                            'ament_flake8.ini')


def write_flake8_config(directory):
    """Write ament's flake8 configuration with every docstring code to ``directory``; return it."""
    config = configparser.ConfigParser()
    config.read(AMENT_CONFIG)
    config['flake8']['docstring-convention'] = 'all'
    path = os.path.join(str(directory), 'flake8.ini')
    with open(path, 'w') as stream:
        config.write(stream)
    return path


def ignored_codes(config_path):
    """Return the codes a flake8 configuration file ignores (ignore and extend-ignore)."""
    config = configparser.ConfigParser()
    config.read(config_path)
    section = config['flake8']
    codes = ','.join(section.get(key, '') for key in ('ignore', 'extend-ignore'))
    return {code.strip() for code in codes.split(',') if code.strip()}
