"""
What a bag may ask a reader to allocate or parse (issue 24, "Files"); no rclpy.

A bag is a file a user may be handed: every size it declares is checked against these caps
before anything is allocated, so a small hostile file costs a bounded amount of memory and
time.  Sizes are bytes.  Anything over a cap is skipped and counted (a record, a chunk) or
refused with one line (a metadata.yaml, a YAML string), never a traceback.
"""

import yaml

#: Decompressed size of one chunk (its declared ``uncompressed_size`` is checked before
#: decompressing, and the output is bounded too).  rosbag2 writes 768 KiB chunks and this
#: package 1 MiB ones; a chunk holds at least one whole message.
MAX_CHUNK_BYTES = 64 << 20
#: Length of one record read at once (outside chunks; inside a chunk the chunk cap bounds it).
MAX_RECORD_BYTES = 256 << 20
#: Decompressed bytes one file may give, as a multiple of its size on disk, with a floor of
#: :data:`MIN_DECOMPRESSED_BYTES`: real ROS data compresses 2-10x (this package's bags:
#: about 2.6x, 4.1x for an arm at rest); a file that asks for more is a compression bomb
#: and its excess chunks are skipped (counted).  Reading costs about 3 us per message, so
#: this also bounds the time of a 10 MB file of tiny messages.
MAX_COMPRESSION_RATIO = 16
MIN_DECOMPRESSED_BYTES = 64 << 20
#: Size of a metadata.yaml that is read at all.
MAX_METADATA_BYTES = 1 << 20
#: Nesting depth of a YAML document (metadata.yaml, offered_qos_profiles).
MAX_YAML_DEPTH = 32
#: Characters of one YAML scalar.
MAX_YAML_STRING = 64 << 10
#: Characters of a YAML text given as a string (offered_qos_profiles of a channel).
MAX_YAML_TEXT = 1 << 20


class YAMLLimitError(yaml.YAMLError):
    """A YAML text exceeds a cap of this module, uses an alias, or does not parse."""


class _BoundedLoader(yaml.SafeLoader):
    """PyYAML's safe loader with a nesting cap, a scalar-size cap and no aliases."""

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent, index):
        """Compose one node after checking depth, alias and scalar size."""
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent):
            raise YAMLLimitError(f'YAML alias *{str(event.anchor)[:40]} not read (aliases are '
                                 'refused)')
        if isinstance(event, yaml.ScalarEvent) and len(event.value) > MAX_YAML_STRING:
            raise YAMLLimitError(f'YAML string of {len(event.value)} characters (more than '
                                 f'{MAX_YAML_STRING})')
        self._depth += 1
        if self._depth > MAX_YAML_DEPTH:
            raise YAMLLimitError(f'YAML nested deeper than {MAX_YAML_DEPTH} levels')
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def load_yaml(text):
    """
    Parse one YAML document (str or bytes) within the caps; raise YAMLLimitError otherwise.

    Every failure (syntax, depth, size, alias, a value Python refuses to build such as an
    integer of more than 4300 digits) is a YAMLLimitError with a one-line reason.
    """
    if len(text) > MAX_YAML_TEXT and isinstance(text, str):
        raise YAMLLimitError(f'YAML text of {len(text)} characters (more than {MAX_YAML_TEXT})')
    loader = None
    try:
        loader = _BoundedLoader(text)  # its reader refuses control characters here already
        return loader.get_single_data()
    except YAMLLimitError:
        raise
    except (yaml.YAMLError, ValueError, TypeError, OverflowError, RecursionError) as err:
        reason = str(err).replace('\n', ' ')
        raise YAMLLimitError(f'{type(err).__name__}: {reason[:200]}') from None
    finally:
        if loader is not None:
            loader.dispose()
