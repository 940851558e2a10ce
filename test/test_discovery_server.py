"""Finding and starting the Fast DDS discovery server from the installed wheels (unit)."""

import os

from nnftsmc_ros.harness import discovery_server as ds
import pytest

pytestmark = pytest.mark.unit


def _touch(path):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, 'w', encoding='utf-8') as f:
        f.write('x')
    return str(path)


def _fake_venv(root):
    """Return {distribution: [files]} as importlib.metadata would give them, files made."""
    sp = os.path.join(root, 'lib', 'python3.11', 'site-packages')
    return {
        'ros-fastrtps': [
            _touch(os.path.join(root, 'bin', 'fastdds')),
            _touch(os.path.join(root, 'bin', ds.EXECUTABLE)),
            _touch(os.path.join(root, 'lib', 'libfastrtps.so.2.14')),
            _touch(os.path.join(sp, 'ros_fastrtps.libs', 'libtinyxml2-1592532c.so.6.0.0')),
            _touch(os.path.join(sp, 'ros_fastrtps.libs', 'libssl-60250281.so.1.1.1k')),
            _touch(os.path.join(sp, 'fastrtps', '_dummy.cpython-311-x86_64-linux-gnu.so')),
            _touch(os.path.join(root, 'include', 'fastdds', 'types.idl')),
            os.path.join(root, 'lib', 'libgone.so'),  # listed in RECORD, not on disk
        ],
        'ros-fastcdr': [_touch(os.path.join(root, 'lib', 'libfastcdr.so.2'))],
    }


def test_library_dirs_are_the_shared_library_directories_in_order():
    paths = ['/v/lib/libfastrtps.so.2.14', '/v/bin/fast-discovery-server', '/v/lib/libx.so',
             '/v/sp/ros_fastrtps.libs/libssl-1.so.1.1.1k', '/v/sp/pkg/_m.cpython-311-x.so',
             '/v/sp/pkg/_m.abi3.so', '/v/share/a.so.txt.d/readme', '/v/lib/../lib/liby.so']
    assert ds.library_dirs(paths) == ['/v/lib', '/v/sp/ros_fastrtps.libs']


def test_find_executable_wants_bin():
    assert ds.find_executable(['/v/share/fast-discovery-server', '/v/bin/fastdds']) is None
    assert ds.find_executable(['/v/bin/fastdds', '/v/bin/fast-discovery-server']) == (
        '/v/bin/fast-discovery-server')


def test_find_server_from_the_wheel_file_lists(tmp_path):
    files = _fake_venv(str(tmp_path))
    install = ds.find_server(lambda name: files.get(name, []), which=lambda name: None)
    assert install.executable == str(tmp_path / 'bin' / ds.EXECUTABLE)
    sp = tmp_path / 'lib' / 'python3.11' / 'site-packages'
    assert install.library_dirs == (str(tmp_path / 'lib'), str(sp / 'ros_fastrtps.libs'))


def test_find_server_falls_back_to_path_then_fails_clearly(tmp_path):
    on_path = ds.find_server(lambda name: [], which=lambda name: '/opt/ros/bin/' + name)
    assert on_path == ds.ServerInstall('/opt/ros/bin/fast-discovery-server', ())
    files = _fake_venv(str(tmp_path))
    os.remove(tmp_path / 'bin' / ds.EXECUTABLE)  # a wheel without the executable
    with pytest.raises(ds.DiscoveryServerError, match='not found.*installed'):
        ds.find_server(lambda name: files.get(name, []), which=lambda name: None)
    with pytest.raises(ds.DiscoveryServerError, match='not installed'):
        ds.find_server(lambda name: [], which=lambda name: None)


def test_server_command_puts_the_libraries_first():
    install = ds.ServerInstall('/v/bin/fast-discovery-server', ('/v/lib', '/v/sp/x.libs'))
    argv, env = ds.server_command('10.1.2.1', 11900, install=install,
                                  inherited_library_path='/usr/local/lib:/v/lib')
    assert argv == ['/v/bin/fast-discovery-server', '-i', '0', '-l', '10.1.2.1', '-p',
                    '11900']
    assert env == {'LD_LIBRARY_PATH': '/v/lib:/v/sp/x.libs:/usr/local/lib'}
    argv, env = ds.server_command('127.0.0.1', install=ds.ServerInstall('/opt/fds', ()),
                                  inherited_library_path='')
    assert argv[-1] == str(ds.DEFAULT_PORT) and env == {}
    for port in (0, 70000):
        with pytest.raises(ds.DiscoveryServerError, match='port'):
            ds.server_command('127.0.0.1', port, install=install)
    with pytest.raises(ds.DiscoveryServerError, match='id'):
        ds.server_command('127.0.0.1', server_id=256, install=install)


def test_client_env():
    assert ds.client_env('10.1.2.1') == {'ROS_DISCOVERY_SERVER': '10.1.2.1:11811'}
    assert ds.client_env('10.1.2.1', 11900, super_client=True) == {
        'ROS_DISCOVERY_SERVER': '10.1.2.1:11900', 'ROS_SUPER_CLIENT': 'TRUE'}


@pytest.mark.processes
def test_the_installed_server_starts_and_stops(tmp_path):
    """The venv's server runs with the found libraries (skipped if it is not installed)."""
    from nnftsmc_ros.harness.procs import ProcessGroup
    try:
        ds.find_server()
    except ds.DiscoveryServerError as exc:
        pytest.skip(str(exc))
    port = 20000 + os.getpid() % 20000
    with ProcessGroup(output=None) as group:
        child = ds.start_server(group, '127.0.0.1', port)
        assert child.running()
        assert any(f'127.0.0.1]:{port}' in line for line in child.tail)
        codes = group.stop_all()
    assert not child.running() and 'discovery_server' in codes
