"""MCAP recording: the writer (:mod:`~tjd.recording.writer`), the reader
(:mod:`~tjd.recording.reader`) and what both agree on (:mod:`~tjd.recording.records`)."""

from .reader import FILE_SUFFIX, METADATA_NAME, Recording, read_recording, read_recordings
from .records import FILE_PREFIX, recording_files, schema_text
from .writer import SCHEMA_NAMES, TOPICS, Recorder

__all__ = [
    "FILE_PREFIX",
    "FILE_SUFFIX",
    "METADATA_NAME",
    "SCHEMA_NAMES",
    "TOPICS",
    "Recorder",
    "Recording",
    "read_recording",
    "read_recordings",
    "recording_files",
    "schema_text",
]
