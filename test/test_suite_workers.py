"""The test suite's parallel workers (pytest-xdist, make test): a ROS domain id each."""

from conftest import worker_domain_id
import pytest

pytestmark = pytest.mark.unit


def test_each_worker_of_a_run_has_a_domain_of_its_own():
    ids = [worker_domain_id('150', f'gw{k}') for k in range(4)]
    assert ids == ['151', '152', '153', '154']  # never the run's own 150, never shared
    assert worker_domain_id('232', 'gw0') == '0' and worker_domain_id('232', 'gw1') == '1'
    assert len({worker_domain_id('231', f'gw{k}') for k in range(3)}) == 3
