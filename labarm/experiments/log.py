"""Moved to :mod:`labarm.tasks.log`; re-exported for the modules that still import it here."""
from labarm.tasks.log import LogWarning, RunLog, events_array, iter_log, read_log, to_jsonable  # noqa: F401
