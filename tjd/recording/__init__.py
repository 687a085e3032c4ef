"""MCAP recording: the writer (:mod:`~tjd.recording.writer`, files in
:mod:`~tjd.recording.files`), the reader (:mod:`~tjd.recording.reader`) and what
both agree on (:mod:`~tjd.recording.records`)."""

from .reader import Recording, read_recording, read_recordings
from .records import (
    FILE_PREFIX,
    FILE_SUFFIX,
    METADATA_NAME,
    SCHEMA_TITLES,
    TOPICS,
    RecordedMessage,
    TimedMessage,
    recording_files,
    schema_text,
)
from .writer import Recorder

__all__ = [
    "FILE_PREFIX",
    "FILE_SUFFIX",
    "METADATA_NAME",
    "SCHEMA_TITLES",
    "TOPICS",
    "RecordedMessage",
    "Recorder",
    "Recording",
    "TimedMessage",
    "read_recording",
    "read_recordings",
    "recording_files",
    "schema_text",
]
