"""modlearn's logging: the ``modlearn`` logger (standard :mod:`logging`), its stderr handler for the
command line (``-v``: DEBUG, default INFO, ``-q``: WARNING and above) and a run's log file
``RUN_DIR/train.log``, added by :func:`modlearn.training.train` for the run and removed at its end.

``train.log`` gets every record, DEBUG included (a run's start and end are DEBUG lines: the command
line's stderr shows them with ``-v``). A library user configures the ``modlearn`` logger as any
other; without configuration Python prints its warnings to stderr.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

LOGGER = "modlearn"
RUN_LOG = "train.log"
#: how a line of ``train.log`` looks
FILE_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"

log = logging.getLogger(LOGGER)


class _Stderr(logging.StreamHandler):
    """Writes to ``sys.stderr`` as it is at each record (tests and runners replace it)."""

    def __init__(self) -> None:
        super().__init__()

    @property
    def stream(self):  # noqa: ANN201
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:  # noqa: ANN001
        pass


def level_for(verbose: bool, quiet: bool) -> int:
    """The stderr level of the command line: DEBUG with ``-v``, WARNING with ``-q``, else INFO."""
    if verbose and quiet:
        raise ValueError("-v/--verbose and -q/--quiet cannot be given together")
    return logging.DEBUG if verbose else logging.WARNING if quiet else logging.INFO


def setup_cli(level: int) -> logging.Handler:
    """Log ``modlearn`` records of ``level`` and above to stderr as ``modlearn: message`` (the
    command line's prefix), once per process (called again, it replaces its handler). The logger
    itself passes everything, so that a run's ``train.log`` is whole whatever ``-v``/``-q`` say."""
    for h in [h for h in log.handlers if isinstance(h, _Stderr)]:
        log.removeHandler(h)
    handler = _Stderr()
    handler.setLevel(level)
    handler.setFormatter(logging.Formatter("modlearn: %(message)s"))
    log.addHandler(handler)
    log.setLevel(logging.DEBUG)
    return handler


def stderr_quiet() -> bool:
    """The command line was asked for warnings and errors only (``-q``): progress reports stay off too."""
    return any(isinstance(h, _Stderr) and h.level > logging.INFO for h in log.handlers)


class RunLog:
    """The log file of one run (``RUN_DIR/train.log``, appended to on resume); :meth:`close` removes
    it from the logger. While it is open the logger passes DEBUG (if nobody set its level)."""

    def __init__(self, run_dir: Path) -> None:
        self.path = Path(run_dir) / RUN_LOG
        self.handler = logging.FileHandler(self.path, encoding="utf-8")
        self.handler.setFormatter(logging.Formatter(FILE_FORMAT))
        self._level = log.level
        if log.level == logging.NOTSET:
            log.setLevel(logging.DEBUG)
        log.addHandler(self.handler)

    def close(self) -> None:
        log.removeHandler(self.handler)
        self.handler.close()
        if self._level == logging.NOTSET:
            log.setLevel(logging.NOTSET)
