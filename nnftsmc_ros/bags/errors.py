"""Errors of the bag package."""


class BagError(Exception):
    """A bag cannot be written or read as asked (the message says why)."""


class SchemaError(BagError):
    """A message type cannot be resolved to a .msg definition."""


# --------------------------------------------------------------------------------------------
# Schemas and type hashes
# --------------------------------------------------------------------------------------------


class BagWriteError(BagError):
    """A message was not written because the disk failed (counted by the writer)."""
