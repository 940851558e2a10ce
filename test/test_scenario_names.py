"""A shipped scenario is named by its file name or stem from any working directory."""

import os

from nnftsmc_ros.arm.scenario import load_scenario, resolve_scenario_path, ScenarioError
from nnftsmc_ros.package_files import find_shipped_file
from nnftsmc_ros.tools import bringup
import pytest

pytestmark = pytest.mark.unit


def test_shipped_names_resolve_from_anywhere(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    shipped = find_shipped_file('config', 'scenarios', 'panda_default.yaml')
    assert resolve_scenario_path('panda_default.yaml') == shipped
    assert resolve_scenario_path('panda_default') == shipped
    assert load_scenario('panda_default').n == 7
    assert load_scenario('paper_default.yaml').name == 'paper_default'


def test_a_file_of_that_name_wins_and_paths_are_kept(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / 'panda_default.yaml').write_text('not: a scenario\n')
    assert resolve_scenario_path('panda_default.yaml') == 'panda_default.yaml'
    with pytest.raises(ScenarioError):
        load_scenario('panda_default.yaml')
    assert resolve_scenario_path(os.path.join('x', 'nope.yaml')) == os.path.join('x', 'nope.yaml')
    assert resolve_scenario_path('nope') == 'nope'


def test_bringup_takes_a_shipped_name(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert bringup.main(['--dry-run', '--scenario', 'jtc_quintic.yaml']) == 0
    shipped = find_shipped_file('config', 'scenarios', 'jtc_quintic.yaml')
    assert f'scenario_file:={shipped}' in capsys.readouterr().out
    assert bringup.main(['--dry-run', '--scenario', 'nope.yaml']) == 1
    assert 'does not exist' in capsys.readouterr().err
