"""Rebuild the metadata of a bag, or copy a damaged bag into a complete one."""

import os
from typing import Dict

from mcap.records import Message

from .errors import BagError
from .metadata import write_metadata
from .reader import BagReader, FileScanner
from .schema import parse_qos
from .writer import BagWriter
from ..files import short_text


def reindex(path: str) -> Dict:
    """
    Rebuild ``metadata.yaml`` of a bag directory from its .mcap files (like reindex).

    Returns the rebuilt ``rosbag2_bagfile_information``; the reader's report of what could
    not be read is in ``information['custom_data']`` only if something was lost (key
    ``nnftsmc_ros.reindex``).
    """
    reader = BagReader(path)
    if not os.path.isdir(reader.path):
        raise BagError(f'reindex needs a bag directory, not {reader.path!r}')
    reader.metadata = None
    information = reader.scan()
    if reader.report.errors:
        information['custom_data'] = dict(information.get('custom_data') or {})
        information['custom_data']['nnftsmc_ros.reindex'] = reader.report.summary()
    write_metadata(reader.path, information)
    return information


def repair(source: str, output: str, compression: str = 'zstd') -> Dict:
    """
    Copy every readable message of a damaged bag into a new, complete bag.

    ``source``: bag directory or .mcap (e.g. left by a SIGKILL: no footer, no
    metadata.yaml); ``output``: the new bag directory (must not exist). Readers that need a
    finished MCAP (rosbags, the mcap indexed reader) then open it. Schemas, QoS and type
    hashes are kept; log and publish times are kept. Returns the new bag information, with
    what could not be read in ``custom_data['nnftsmc_ros.repair']`` when anything was lost.
    """
    reader = BagReader(source)
    report = reader._new_report()
    writer = BagWriter(output, compression=compression)
    refused = {}
    try:
        for path in reader.files:
            report.files.append(path)
            scanner = FileScanner(path, report, reader.root)
            for record in scanner.records():
                if not isinstance(record, Message):
                    continue
                channel = scanner.channels.get(record.channel_id)
                if channel is None:
                    report.skipped_messages += 1
                    continue
                if channel.topic in refused:
                    refused[channel.topic][1] += 1
                    continue
                if not writer.has_topic(channel.topic):
                    reason = _add_topic(writer, channel, scanner.schemas.get(channel.schema_id))
                    if reason:
                        refused[channel.topic] = [reason, 1]
                        continue
                writer.write(channel.topic, record.data, record.log_time, record.publish_time,
                             record.sequence)
                report.messages += 1
        for topic, (reason, count) in refused.items():
            report.skipped_messages += count
            report.add_error(f'{count} message(s) of topic {short_text(topic)} not copied: '
                             f'{reason}')
        if report.errors:
            writer.set_custom_data('nnftsmc_ros.repair', report.summary())
    finally:
        information = writer.close()
    return information


def _add_topic(writer: BagWriter, channel, schema) -> str:
    """Declare a channel's topic in the repaired bag; return '' or why it cannot be copied."""
    if schema is None:
        return f'its schema (id {channel.schema_id}) was lost'
    try:
        writer.add_topic(channel.topic, schema.name,
                         parse_qos(channel.metadata.get('offered_qos_profiles', '')),
                         channel.metadata.get('topic_type_hash', ''),
                         schema=schema.data.decode('utf-8', errors='replace'))
    except BagError as err:
        text = str(err)
        return text if len(text) <= 300 else text[:300] + '...'
    return ''
