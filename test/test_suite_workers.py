"""The suite's xdist workers (make test): a ROS domain id each, the long modules first."""

from pathlib import Path
from types import SimpleNamespace

from conftest import long_modules_first, worker_domain_id
import pytest

pytestmark = pytest.mark.unit


def test_each_worker_of_a_run_has_a_domain_of_its_own():
    ids = [worker_domain_id('150', f'gw{k}') for k in range(4)]
    assert ids == ['151', '152', '153', '154']  # never the run's own 150, never shared
    assert worker_domain_id('232', 'gw0') == '0' and worker_domain_id('232', 'gw1') == '1'
    assert len({worker_domain_id('231', f'gw{k}') for k in range(3)}) == 3


def test_long_modules_run_first_and_each_module_keeps_its_order():
    items = [SimpleNamespace(path=Path(f'test/{m}.py'), name=f'{m}:{k}')
             for m in ('test_a', 'test_rl', 'test_b', 'test_train_from_bags') for k in range(2)]
    order = [item.name for item in long_modules_first(items)]
    assert order == ['test_train_from_bags:0', 'test_train_from_bags:1', 'test_rl:0',
                     'test_rl:1', 'test_a:0', 'test_a:1', 'test_b:0', 'test_b:1']
