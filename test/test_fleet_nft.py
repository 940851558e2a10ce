"""fleet --block-multicast without nft: one line saying how to install it (issue 25 item 12)."""

from nnftsmc_ros.tools import fleet
import pytest

pytestmark = pytest.mark.unit


def test_block_multicast_without_nft_is_one_line(monkeypatch, capsys, tmp_path):
    """No nft anywhere: exit 1 before anything starts, one line naming the package."""
    monkeypatch.setattr(fleet.shutil, 'which', lambda name, path=None: None)
    assert fleet.find_nft() is None
    code = fleet.main(['--actors', '1', '--episodes', '1', '--hosts', '--block-multicast',
                       '--output', str(tmp_path / 'f')])
    assert code == 1
    err = capsys.readouterr().err
    assert err == ('fleet: error: --block-multicast needs nft (nftables), which is not '
                   'installed (apt-get install nftables)\n')
    assert not (tmp_path / 'f').exists()


def test_find_nft_looks_in_sbin(monkeypatch):
    """The nft binary lives in /usr/sbin, often not on a user's PATH: looked for there too."""
    seen = {}
    monkeypatch.setattr(fleet.shutil, 'which',
                        lambda name, path=None: seen.setdefault('path', path) and None)
    monkeypatch.setenv('PATH', '/usr/bin')
    fleet.find_nft()
    assert seen['path'].split(':') == ['/usr/bin', '/usr/sbin', '/sbin']
