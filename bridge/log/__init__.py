"""The MCAP log of a run: its topics and records (:mod:`.topics`, the namespace ``T``), the
writer (:class:`LogWriter`), the reader (:class:`LogReader`), the replay of its traffic
(:mod:`.replay`).

Importing this package loads neither SUMO nor the swarm; analysis reads logs through it.
"""

from bridge.log.reader import LogReader
from bridge.log.settings import LogSettings
from bridge.log.writer import LogWriter, RunInterrupted

__all__ = ["LogReader", "LogSettings", "LogWriter", "RunInterrupted"]
