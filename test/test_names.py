"""names.py is the lowest module: it imports nothing of the package (no arrow up from it)."""

import ast
from pathlib import Path

from nnftsmc_ros import names
import pytest

pytestmark = pytest.mark.unit


def test_names_imports_nothing_of_the_package():
    """No relative import and no ``nnftsmc_ros`` import in names.py (its whole source)."""
    tree = ast.parse(Path(names.__file__).read_text(encoding='utf-8'))
    imports = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            imports.append(('.' * node.level) + (node.module or ''))
        elif isinstance(node, ast.Import):
            imports.extend(alias.name for alias in node.names)
    ours = [m for m in imports if m.startswith('.') or m.split('.')[0] == 'nnftsmc_ros']
    assert ours == [], ours


def test_law_names_have_one_home():
    """The laws' names are control.controllers.LAW_NAMES; names.py keeps no copy of them."""
    from nnftsmc_ros.control.controllers import LAW_NAMES
    copies = [key for key, value in vars(names).items()
              if isinstance(value, tuple) and set(value) & set(LAW_NAMES)]
    assert copies == [], copies
