"""Scenario files for tests: a shipped scenario with another duration."""

import os

import yaml

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))


def short_scenario(tmp_path, name, duration):
    """Write config/scenarios/<name>.yaml with another duration (s) to tmp_path."""
    with open(os.path.join(ROOT, 'config', 'scenarios', name + '.yaml'), encoding='utf-8') as f:
        data = yaml.safe_load(f)
    data['duration'] = duration
    path = tmp_path / f'{name}_short.yaml'
    path.write_text(yaml.safe_dump(data), encoding='utf-8')
    return str(path)
