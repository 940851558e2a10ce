"""Command line of bags: ``bag info|reindex|repair``."""

import argparse
import os
import sys

from ..bags import BagError, BagReader, reindex, repair
from ..bags.metadata import METADATA_FILE


def main(argv=None) -> int:
    """
    Command line: ``python -m nnftsmc_ros.tools.bag info|reindex|repair ...``.

    ``info <bag>``: topics, types and message counts as read from the files, and what could
    not be read. ``reindex <bag_dir>``: rebuild metadata.yaml. ``repair <bag> <new_dir>``:
    copy the readable messages into a new complete bag. Exit code 0 when the bag is
    undamaged, 2 when something could not be read, 1 on error.
    """
    from nnftsmc_ros.tools.cli import HelpFormatter
    parser = argparse.ArgumentParser(prog='python -m nnftsmc_ros.tools.bag',
                                     description='Inspect, reindex or repair rosbag2 MCAP '
                                     'bags (directory or .mcap).')
    parser.formatter_class = HelpFormatter
    sub = parser.add_subparsers(dest='command', required=True)
    sub.add_parser('info', help='list topics and counts').add_argument('bag')
    sub.add_parser('reindex', help='rebuild metadata.yaml').add_argument('bag')
    rep = sub.add_parser('repair', help='copy readable messages into a new bag')
    rep.add_argument('bag')
    rep.add_argument('output')
    args = parser.parse_args(argv)
    try:
        if args.command == 'reindex':
            info = reindex(args.bag)
            print(f'wrote {os.path.join(args.bag, METADATA_FILE)}: '
                  f'{info["message_count"]} messages')
            return 2 if 'nnftsmc_ros.reindex' in info['custom_data'] else 0
        if args.command == 'repair':
            info = repair(args.bag, args.output)
            print(f'wrote {args.output}: {info["message_count"]} messages')
            lost = info['custom_data'].get('nnftsmc_ros.repair')
            if lost:
                print(lost)
            return 2 if lost else 0
        reader = BagReader(args.bag)
        reader.metadata = None
        info = reader.scan()
        seconds = info['duration']['nanoseconds'] / 1e9
        print(f'bag: {reader.path}\nfiles: {len(reader.files)}\n'
              f'messages: {info["message_count"]}\nduration: {seconds:.3f} s\n'
              f'start: {info["starting_time"]["nanoseconds_since_epoch"]} ns')
        for topic in info['topics_with_message_count']:
            meta = topic['topic_metadata']
            print(f'  {meta["name"]}  {meta["type"]}  {topic["message_count"]}')
        print(reader.report.summary())
        return 0 if reader.report.ok else 2
    except BagError as err:
        print(f'error: {err}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))
