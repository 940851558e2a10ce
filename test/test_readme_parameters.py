"""
README's "Nodes and parameters": the names and defaults it gives are the declared ones.

The arm_sim and controller tables: every parameter named in the first column is declared
(``arm.sim_params.SPECS``, ``control.parameters.PARAMETERS``; ``<law>.<gain>`` rows aside),
and every default in backticks in the second column (by position: ``a``, ``b`` | ``1``,
``2``; a name without one is left out) equals the declared default and the value in
``config/<node>.yaml``.  The laws listed for ``control_law`` are ``LAW_NAMES``.  The trainer,
recorder and player paragraphs: every name in backticks is a parameter the node declares
(read from the node's source: its ``PARAMETERS`` keys and ``declare_parameter('name', ...)``
calls), and a default given in parentheses (``qos_depth`` (1000)) is the declared one.
"""

import ast
from pathlib import Path
import re

from nnftsmc_ros.arm.sim_params import SPECS
from nnftsmc_ros.control.controllers import LAW_NAMES
from nnftsmc_ros.control.parameters import PARAMETERS
import pytest
import yaml

pytestmark = pytest.mark.unit

REPO = Path(__file__).resolve().parents[1]
SECTION = re.compile(r'^## Nodes and parameters\n(.*?)^## ', re.M | re.S)


def section():
    """Return the text of README's "Nodes and parameters" section."""
    match = SECTION.search((REPO / 'README.md').read_text(encoding='utf-8'))
    assert match, 'README has no "## Nodes and parameters" section'
    return match.group(1)


def table(node):
    """Return the rows [(names, defaults, meaning cell)] of the table under **<node>**."""
    text = section()
    start = text.index(f'**{node}**')
    rows = []
    for line in text[start:].splitlines()[1:]:
        if rows and not line.startswith('|'):
            break
        if not line.startswith('|') or line.startswith('|---') or 'parameter |' in line:
            continue
        cells = re.split(r'(?<!\\)\|', line.strip().strip('|'))
        names = re.findall(r'`([^`]+)`', cells[0])
        defaults = [yaml.safe_load(v) for v in re.findall(r'`([^`]+)`', cells[1])]
        rows.append((names, defaults, cells[2]))
    assert rows, node
    return rows


def config(node):
    """Return the ros__parameters of config/<node>.yaml."""
    data = yaml.safe_load((REPO / 'config' / f'{node}.yaml').read_text(encoding='utf-8'))
    return data[node]['ros__parameters']


def check_table(node, declared):
    """Check the names and defaults of a node's README table against ``declared``."""
    params = config(node)
    pairs = 0
    for names, defaults, _ in table(node):
        if any('<' in name for name in names):
            continue
        for i, name in enumerate(names):
            assert name in declared, f'README {node} table: {name!r} is no parameter'
            if i >= len(defaults):
                continue
            readme = defaults[i]
            assert readme == declared[name], (node, name, readme, declared[name])
            if name in params:
                assert readme == params[name], (node, name, readme, params[name])
            pairs += 1
    return pairs


def test_arm_sim_table_is_the_schema_and_the_params_file():
    """arm_sim: names declared, defaults = sim_params.SPECS = config/arm_sim.yaml."""
    pairs = check_table('arm_sim', {name: spec.default for name, spec in SPECS.items()})
    assert pairs >= 10, pairs


def test_controller_table_is_the_schema_and_the_params_file():
    """Controller: names declared, defaults = parameters.PARAMETERS = config/controller.yaml."""
    pairs = check_table('controller', {name: p.default for name, p in PARAMETERS.items()})
    assert pairs >= 8, pairs
    [(_, _, meaning)] = [row for row in table('controller') if row[0] == ['control_law']]
    listed = tuple(re.findall(r'`([a-z_]+)`', meaning.split(';')[0]))
    assert listed == LAW_NAMES, listed


def declared_in_source(path):
    """Return {name: default or None} of the parameters a node module declares (ast)."""
    tree = ast.parse(path.read_text(encoding='utf-8'))
    found = {}
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and getattr(node.func, 'attr', '') == 'declare_parameter'
                and node.args and isinstance(node.args[0], ast.Constant)):
            default = node.args[1] if len(node.args) > 1 else None
            found[node.args[0].value] = (ast.literal_eval(default)
                                         if isinstance(default, ast.Constant) else None)
        if (isinstance(node, ast.Assign) and any(getattr(t, 'id', '') == 'PARAMETERS'
                                                 for t in node.targets)
                and isinstance(node.value, ast.Dict)):
            for key in node.value.keys:
                found.setdefault(key.value, None)
    return found


@pytest.mark.parametrize('node', ['trainer', 'recorder', 'player'])
def test_paragraph_parameters_are_declared(node):
    """Trainer, recorder, player: every named parameter exists; given defaults are right."""
    text = section()
    paragraph = text[text.index(f'**{node}**'):]
    paragraph = re.split(r'\*\*\w+\*\*|\n\n', paragraph[len(node) + 4:])[0]
    declared = declared_in_source(REPO / 'nnftsmc_ros' / 'nodes' / f'{node}.py')
    names = [n for n in re.findall(r'`([a-z_]+)`', paragraph) if n != 'weights_key']
    assert len(names) >= 5, (node, names)
    for name in names:
        assert name in declared, f'README {node}: {name!r} is not declared'
    for name, value in re.findall(r'`([a-z_]+)` \(([^)\s]+)\)', paragraph):
        if declared.get(name) is not None:
            assert yaml.safe_load(value) == declared[name], (node, name, value)
