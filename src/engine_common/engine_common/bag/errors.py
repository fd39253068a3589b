"""Errors the bag tools report to users (a clear line, never a traceback)."""


class BagError(Exception):
    """A bag that cannot be opened, read or written, with the reason."""
