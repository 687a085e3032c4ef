"""``tjd info FILE``: what a recording holds (topics, counts, schemas, time span, version)."""

from __future__ import annotations

import argparse
import json
import sys
from datetime import datetime, timezone

__all__ = ["HELP", "add_arguments", "info_dict", "main"]

HELP = "show the topics, message counts, time span and tjd version of MCAP recordings"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``tjd info``."""
    parser.add_argument("paths", nargs="+", metavar="FILE", help="MCAP recordings")
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")


def _iso(ns: int) -> str:
    return datetime.fromtimestamp(ns / 1e9, tz=timezone.utc).isoformat(timespec="milliseconds")


def info_dict(rec) -> dict:
    """Summary of a :class:`~tjd.recording.Recording` as plain data."""
    counts = rec.topic_counts()
    times = [m[1] for m in rec.messages]
    topics = sorted(set(rec.schemas) | set(counts))
    return {
        "path": rec.path,
        "size_bytes": rec.size_bytes,
        "recovered": rec.recovered,
        "reader": rec.reader,
        "stop_reason": rec.stop_reason,
        "messages": len(rec.messages),
        "undecodable": rec.undecodable,
        "topics": [
            {"topic": t, "schema": rec.schemas.get(t, ""), "messages": counts.get(t, 0)}
            for t in topics
        ],
        "start_ns": min(times) if times else None,
        "end_ns": max(times) if times else None,
        "duration_s": (max(times) - min(times)) / 1e9 if times else None,
        "tjd_version": rec.metadata.get("version"),
        "host": rec.metadata.get("host"),
        "metadata_keys": sorted(rec.metadata),
    }


def _text(d: dict) -> str:
    lines = [f"file:      {d['path']} ({d['size_bytes']} bytes)"]
    if d["recovered"]:
        lines.append(
            f"state:     cut short (crash?): streaming reader recovered {d['messages']} "
            f"messages up to the last complete chunk ({d['stop_reason']})"
        )
    else:
        lines.append(f"state:     finished (read through its index), {d['messages']} messages")
    lines.append(f"tjd:       {d['tjd_version'] or 'unknown'} on host {d['host'] or 'unknown'}")
    if d["start_ns"] is not None:
        lines.append(
            f"span:      {_iso(d['start_ns'])} .. {_iso(d['end_ns'])} ({d['duration_s']:.3f} s)"
        )
    else:
        lines.append("span:      (no messages)")
    width = max([len(t["topic"]) for t in d["topics"]] + [5])
    lines.append(f"{'topic':<{width}}  {'messages':>8}  schema")
    for t in d["topics"]:
        lines.append(f"{t['topic']:<{width}}  {t['messages']:>8}  {t['schema'] or '-'}")
    if d["undecodable"]:
        lines.append(f"undecodable messages: {d['undecodable']}")
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    """Print the summary of each file; exit 0, or 2 when a file could not be read."""
    from ..errors import RecordingError
    from ..recording import read_recording

    status = 0
    out = []
    for i, path in enumerate(args.paths):
        try:
            rec = read_recording(path)
        except RecordingError as exc:
            print(f"tjd info: {exc}", file=sys.stderr)
            status = 2
            continue
        d = info_dict(rec)
        if args.json:
            out.append(d)
        else:
            if i:
                print()
            print(_text(d))
    if args.json:
        print(json.dumps(out if len(args.paths) > 1 else (out[0] if out else None), indent=2))
    return status


if __name__ == "__main__":  # pragma: no cover - convenience
    p = argparse.ArgumentParser(prog="tjd info", description=HELP)
    add_arguments(p)
    sys.exit(main(p.parse_args()))
