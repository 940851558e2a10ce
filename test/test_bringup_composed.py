"""``bringup --composed``: the loop in one process with the episode report (was a KeyError)."""

import pytest

pytestmark = pytest.mark.processes


def test_bringup_composed_reports_its_episodes(tmp_path):
    from ros_graph_test_utils import run_bringup, write_scenario
    path = write_scenario(tmp_path / 'short.yaml', duration=0.5)  # 500 ticks
    code, out = run_bringup(tmp_path, '--composed', '--law', 'nnftsmc', '--scenario', path,
                            '--loop', '--episodes', '2')
    assert code == 0, out  # before: "error: KeyError: 'controller'", exit 1
    assert '[bringup] started composed' in out, out
    lines = [x for x in out.splitlines() if x.startswith('[bringup] episode ')
             and ' done: ' in x]
    assert len(lines) == 2 and all('E_s = ' in x for x in lines), out
    assert '2 episodes done (--episodes): stopping' in out
