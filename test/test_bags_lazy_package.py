"""
``nnftsmc_ros.bags`` loads a module when one of its names is first used (PEP 562).

Every node imports the package through ``ros.messages`` for the schema helpers; the reader,
writer and repair (mcap) load only where a bag is read or written.
"""

import subprocess
import sys

import pytest

pytestmark = pytest.mark.unit


def run(code):
    """Run ``code`` in a fresh interpreter (no module loaded yet); return its stdout."""
    return subprocess.run([sys.executable, '-c', code], check=True, text=True,
                          capture_output=True, timeout=120).stdout


def test_the_schema_names_load_no_mcap():
    """The names ``ros.messages`` takes from the package leave the reader and mcap unloaded."""
    out = run('import sys\n'
              'from nnftsmc_ros.bags import normalize_type_name, SchemaError\n'
              'from nnftsmc_ros.bags.errors import BagError\n'
              'print(sorted(m for m in sys.modules\n'
              '             if m.startswith(("mcap", "nnftsmc_ros.bags"))))')
    loaded = eval(out)
    assert 'nnftsmc_ros.bags.schema' in loaded, loaded
    assert not [m for m in loaded if m.startswith('mcap') or m.split('.')[-1]
                in ('reader', 'writer', 'repair', 'metadata')], loaded


@pytest.mark.parametrize('first', ['names', 'submodule'])
def test_every_public_name_is_its_modules_object(first):
    """Each name of ``__all__`` is its module's object; ``repair`` stays the function."""
    load_first = ('import nnftsmc_ros.bags.repair\n' if first == 'submodule'
                  else 'from nnftsmc_ros.bags import reindex\n')
    out = run(load_first
              + 'import importlib, types\n'
              'import nnftsmc_ros.bags as bags\n'
              'wrong = [n for n in bags.__all__ if getattr(bags, n) is not getattr(\n'
              '    importlib.import_module("nnftsmc_ros.bags." + bags._MODULE_OF[n]), n)]\n'
              'function = not isinstance(bags.repair, types.ModuleType)\n'
              'print(wrong, callable(bags.repair) and function,\n'
              '      sorted(set(bags.__all__) - set(dir(bags))))\n'
              'from nnftsmc_ros.bags import *  # noqa\n'
              'print(BagWriter.__module__, repair.__module__)\n')
    assert out.split('\n')[:2] == ['[] True []',
                                   'nnftsmc_ros.bags.writer nnftsmc_ros.bags.repair'], out


def test_an_unknown_name_is_an_attribute_error():
    """A name the package does not have fails as for any module."""
    import nnftsmc_ros.bags as bags
    with pytest.raises(AttributeError, match="has no attribute 'no_such_name'"):
        bags.no_such_name  # noqa: B018
