"""Logging for the tjd processes: stdlib logging, one line per event, journald-aware.

On a terminal (or any file) lines look like
``2026-12-12 13:40:00,123 WARNING tjd.daemon: message``. Under systemd, when
stderr is connected to the journal (``$JOURNAL_STREAM`` equals stderr's
``device:inode``, see systemd.exec(5)), timestamps are dropped (journald
adds its own) and every line starts with an sd-daemon(3) ``<N>`` syslog
priority prefix so the journal records the level (``journalctl -p warning``).
"""

from __future__ import annotations

import logging
import os
import sys
from typing import TextIO

from ..errors import ConfigError

__all__ = [
    "LEVELS",
    "SYSLOG_PRIORITIES",
    "JournalFormatter",
    "configure_logging",
    "is_journal_stream",
    "parse_level",
]

LEVELS: dict[str, int] = {
    "debug": logging.DEBUG,
    "info": logging.INFO,
    "warning": logging.WARNING,
    "error": logging.ERROR,
    "critical": logging.CRITICAL,
}

# sd-daemon(3): <7> debug, <6> info, <5> notice, <4> warning, <3> err, <2> crit.
SYSLOG_PRIORITIES: dict[int, int] = {
    logging.DEBUG: 7,
    logging.INFO: 6,
    logging.WARNING: 4,
    logging.ERROR: 3,
    logging.CRITICAL: 2,
}

TEXT_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"
JOURNAL_FORMAT = "%(name)s: %(message)s"

# Marks the handler this module installed, so a second call replaces it
# instead of adding another one.
_HANDLER_ATTR = "_tjd_logsetup"


def parse_level(level: str) -> int:
    """Map a config level name (``debug``..``critical``, any case) to a logging level.

    Raises :class:`ConfigError` for key ``log.level`` otherwise.
    """
    if isinstance(level, str) and level.strip().lower() in LEVELS:
        return LEVELS[level.strip().lower()]
    raise ConfigError(
        "log.level",
        f"must be one of {', '.join(LEVELS)}, got {level!r}",
    )


def _priority(levelno: int) -> int:
    # Custom levels between the standard ones take the next more severe priority.
    for threshold in (logging.CRITICAL, logging.ERROR, logging.WARNING, logging.INFO):
        if levelno >= threshold:
            return SYSLOG_PRIORITIES[threshold]
    return SYSLOG_PRIORITIES[logging.DEBUG]


class JournalFormatter(logging.Formatter):
    """No timestamp, ``<N>`` priority prefix on every line.

    journald splits stderr at newlines, so a traceback's continuation lines
    get the prefix too and keep the record's level.
    """

    def __init__(self) -> None:
        super().__init__(JOURNAL_FORMAT)

    def format(self, record: logging.LogRecord) -> str:
        prefix = f"<{_priority(record.levelno)}>"
        text = super().format(record)
        return "\n".join(prefix + line for line in text.split("\n"))


def is_journal_stream(
    stream: TextIO, environ: os._Environ[str] | dict[str, str] | None = None
) -> bool:
    """True when ``stream`` is the journal connection named by ``$JOURNAL_STREAM``.

    systemd sets ``JOURNAL_STREAM=<device>:<inode>`` (decimal) for the
    stdout/stderr it connects to journald; a process whose stderr was
    redirected since then must not trust the variable alone.
    """
    env = os.environ if environ is None else environ
    value = env.get("JOURNAL_STREAM", "")
    dev_text, sep, ino_text = value.partition(":")
    if not sep:
        return False
    try:
        dev, ino = int(dev_text), int(ino_text)
        st = os.fstat(stream.fileno())
    except (ValueError, OSError, AttributeError):
        # io.UnsupportedOperation (StringIO.fileno) is an OSError subclass.
        return False
    return st.st_dev == dev and st.st_ino == ino


def configure_logging(level: str = "info", *, stream: TextIO | None = None) -> None:
    """Configure the root logger: one handler writing to ``stream`` (default: sys.stderr).

    ``level`` is a config name (``debug``, ``info``, ``warning``, ``error``,
    ``critical``); anything else raises :class:`ConfigError` (``log.level``)
    before anything changes. Idempotent: calling again (e.g. on SIGHUP with a
    new level) replaces the handler installed earlier and never adds a second
    one; handlers installed by others are left alone.
    """
    levelno = parse_level(level)
    out = sys.stderr if stream is None else stream
    handler = logging.StreamHandler(out)
    handler.setFormatter(
        JournalFormatter() if is_journal_stream(out) else logging.Formatter(TEXT_FORMAT)
    )
    setattr(handler, _HANDLER_ATTR, True)

    root = logging.getLogger()
    for old in list(root.handlers):
        if getattr(old, _HANDLER_ATTR, False):
            root.removeHandler(old)
            # Do not close: the stream (stderr) is not ours to close.
    root.addHandler(handler)
    root.setLevel(levelno)
    logging.captureWarnings(True)
