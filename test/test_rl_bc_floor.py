"""The per-joint floor of the RL stage's behaviour-cloning weight (``RLConfig.bc_end``)."""

from dataclasses import replace

from nnftsmc_ros.learning.compensator import ActorWeights, load_checkpoint
from nnftsmc_ros.learning.rl import check_bc_end, quick_rl_config, train_rl
from nnftsmc_ros.tools.train import main as train_main
import numpy as np
import pytest
from rl_test_utils import SHORT_TRAIN

pytestmark = pytest.mark.unit


def test_check_bc_end():
    """One number: None (one floor); two: the pair; bad values and counts refused."""
    assert check_bc_end(0.2) is None
    assert check_bc_end((0.2, 1.0)) == [0.2, 1.0]
    for bad, why in ((float('nan'), 'finite'), (-0.1, '>= 0'), ((0.1, 0.2, 0.3), '1 floor or 2'),
                     ((0.1, float('inf')), 'finite')):
        with pytest.raises(ValueError, match=why):
            check_bc_end(bad)


def test_per_joint_floors_reach_each_joint():
    """
    The BC weight decays to each joint's own floor; equal floors are the one floor, bit for bit.

    With the decay over 20 % of the actor updates, the last logged weights are the floors;
    a run with (0.3, 0.3) gives the same weights as the run with 0.3; (0.3, 1.0) does not.
    """
    cfg = quick_rl_config(bc_start=1.0, bc_end=0.3, bc_decay=0.2, validate_every=100)
    start = ActorWeights.random(seed=2)
    one = train_rl(cfg, start=start)
    same = train_rl(replace(cfg, bc_end=(0.3, 0.3)), start=start)
    assert np.array_equal(one.weights.to_flat()[0], same.weights.to_flat()[0])
    bc_one = [e['bc_weight'] for e in one.log if 'bc_weight' in e]
    assert isinstance(bc_one[-1], float) and bc_one[-1] == pytest.approx(0.3)
    split = train_rl(replace(cfg, bc_end=(0.3, 1.0)), start=start)
    bc = [e['bc_weight'] for e in split.log if 'bc_weight' in e]
    assert bc[0] == [1.0, 1.0]
    assert bc[-1] == pytest.approx([0.3, 1.0])
    assert any(b[0] < 1.0 for b in bc[1:-1])  # joint 1 decayed on the way
    assert all(b[1] == 1.0 for b in bc)       # joint 2 held at its floor (= its start)
    assert not np.array_equal(split.weights.to_flat()[0], one.weights.to_flat()[0])
    with pytest.raises(ValueError, match='bc_end'):
        train_rl(replace(cfg, bc_end=(0.3, -1.0)), start=start)


def test_train_cli_per_joint_bc_end(tmp_path, capsys):
    """--rl-bc-end takes 1 or 2 floors; the pair reaches the RL config in the metadata."""
    out = tmp_path / 'ck.npz'
    args = SHORT_TRAIN + ['--output', str(out)]
    assert train_main(args + ['--rl-bc-end', '0.2', '0.8']) == 0
    _, meta = load_checkpoint(str(out))
    assert meta['rl']['config']['bc_end'] == [0.2, 0.8]
    assert train_main(args + ['--rl-bc-end', '0.2']) == 0
    _, meta = load_checkpoint(str(out))
    assert meta['rl']['config']['bc_end'] == 0.2
    out.unlink()
    for bad in (['0.1', '0.2', '0.3'], ['nan'], ['-1']):  # refused before any training
        with pytest.raises(SystemExit) as exit_:
            train_main(args + ['--rl-bc-end', *bad])
        assert exit_.value.code == 2
        assert capsys.readouterr().err.strip().splitlines()[-1].startswith(
            'train: error: argument --rl-bc-end')
        assert not out.exists()
