"""
Make the key file that the trainer and the controllers share to sign actor weights.

::

    nnftsmc weights-key                     # the default: $ROS_HOME/nnftsmc_ros/weights.key
    nnftsmc weights-key --output run/w.key  # a per-run key (pass it as weights_key_file)
    nnftsmc weights-key --output k.key --force   # replace an existing key

The key is 32 random bytes as hex, mode 0600 (see
:mod:`nnftsmc_ros.learning.weights_auth`).  Copy the same file to every host of a deployment.
Prints the path; exits 1 with one line on an error (an existing key without ``--force``).
Also the executable ``weights_key``, an alias of the verb as the other tools' are.
"""

import argparse
import sys

from nnftsmc_ros.learning.weights_auth import default_key_path, generate_key


def main(argv=None):
    """Entry point of ``weights_key``."""
    parser = argparse.ArgumentParser(prog='weights_key', description=__doc__.split('\n')[1])
    parser.add_argument('--output', default=default_key_path(),
                        help='key file to write (default %(default)s)')
    parser.add_argument('--force', action='store_true', help='replace an existing key file')
    ns = parser.parse_args(argv)
    try:
        path = generate_key(ns.output, overwrite=ns.force)
    except FileExistsError:
        print(f'weights_key: error: {ns.output} exists (use --force to replace it)',
              file=sys.stderr)
        return 1
    except OSError as exc:
        print(f'weights_key: error: cannot write {ns.output}: {exc}', file=sys.stderr)
        return 1
    print(path)
    return 0


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))
