"""configure_logging: text format, journald detection and priorities, idempotence, bad levels."""

from __future__ import annotations

import io
import logging
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from tjd.daemon.logsetup import configure_logging, is_journal_stream, parse_level
from tjd.errors import ConfigError

TIMESTAMPED = re.compile(
    r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3} (DEBUG|INFO|WARNING|ERROR|CRITICAL) [\w.]+: "
)


@pytest.fixture(autouse=True)
def restore_root_logger() -> Iterator[None]:
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    for h in list(root.handlers):
        if h not in handlers:
            root.removeHandler(h)
    root.setLevel(level)
    logging.captureWarnings(False)


def _ours() -> list[logging.Handler]:
    return [h for h in logging.getLogger().handlers if getattr(h, "_tjd_logsetup", False)]


def _journal_env(path: Path) -> str:
    st = os.stat(path)
    return f"{st.st_dev}:{st.st_ino}"


def test_text_format_and_level(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("JOURNAL_STREAM", raising=False)
    buf = io.StringIO()
    configure_logging("warning", stream=buf)
    log = logging.getLogger("tjd.test")
    log.info("hidden")
    log.warning("limit %s exceeded", "velocity")
    log.error("boom")
    lines = buf.getvalue().splitlines()
    assert len(lines) == 2
    assert TIMESTAMPED.match(lines[0]) and lines[0].endswith(
        " WARNING tjd.test: limit velocity exceeded"
    )
    assert TIMESTAMPED.match(lines[1]) and lines[1].endswith(" ERROR tjd.test: boom")
    assert logging.getLogger().level == logging.WARNING


def test_idempotent_and_reconfigurable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("JOURNAL_STREAM", raising=False)
    first, second = io.StringIO(), io.StringIO()
    configure_logging("info", stream=first)
    configure_logging("info", stream=first)
    assert len(_ours()) == 1
    logging.getLogger("tjd.x").info("once")
    assert first.getvalue().count("once") == 1
    # Reconfigure (SIGHUP): new level and stream, still one handler.
    configure_logging("debug", stream=second)
    assert len(_ours()) == 1
    logging.getLogger("tjd.x").debug("dbg")
    assert "dbg" in second.getvalue()
    assert "dbg" not in first.getvalue()


@pytest.mark.parametrize("bad", ["verbose", "", "warn ing", 3, None])
def test_invalid_level(bad: object) -> None:
    before = list(logging.getLogger().handlers)
    with pytest.raises(ConfigError) as info:
        configure_logging(bad, stream=io.StringIO())  # type: ignore[arg-type]
    assert info.value.key == "log.level"
    assert repr(bad) in str(info.value)
    assert "debug, info, warning, error, critical" in str(info.value)
    assert logging.getLogger().handlers == before  # nothing changed


def test_level_names_any_case() -> None:
    assert parse_level("DEBUG") == logging.DEBUG
    assert parse_level(" Warning ") == logging.WARNING
    assert parse_level("critical") == logging.CRITICAL


def test_journald_format(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "journal.log"
    with open(path, "w", encoding="utf-8") as stream:
        monkeypatch.setenv("JOURNAL_STREAM", _journal_env(path))
        assert is_journal_stream(stream)
        configure_logging("debug", stream=stream)
        log = logging.getLogger("tjd.daemon")
        log.debug("d")
        log.info("i")
        log.warning("w")
        log.error("e")
        log.critical("c")
        try:
            raise RuntimeError("kaput")
        except RuntimeError:
            log.exception("failed")
        stream.flush()
    lines = path.read_text(encoding="utf-8").splitlines()
    assert lines[:5] == [
        "<7>tjd.daemon: d",
        "<6>tjd.daemon: i",
        "<4>tjd.daemon: w",
        "<3>tjd.daemon: e",
        "<2>tjd.daemon: c",
    ]
    assert lines[5] == "<3>tjd.daemon: failed"
    # Every traceback line keeps the error priority.
    rest = lines[6:]
    assert rest and all(line.startswith("<3>") for line in rest)
    assert rest[-1] == "<3>RuntimeError: kaput"


def test_journal_stream_must_match_the_stream(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    other = tmp_path / "other"
    other.write_text("")
    path = tmp_path / "stderr.log"
    with open(path, "w", encoding="utf-8") as stream:
        monkeypatch.setenv("JOURNAL_STREAM", _journal_env(other))  # stderr was redirected since
        assert not is_journal_stream(stream)
        for bad in ("garbage", "1:", ":2", ""):
            monkeypatch.setenv("JOURNAL_STREAM", bad)
            assert not is_journal_stream(stream)
        configure_logging("info", stream=stream)
        logging.getLogger("tjd.y").info("plain")
        stream.flush()
    assert TIMESTAMPED.match(path.read_text(encoding="utf-8"))
    monkeypatch.setenv("JOURNAL_STREAM", "1:2")
    assert not is_journal_stream(io.StringIO())  # no file descriptor


def test_default_stream_is_stderr_in_a_real_process(tmp_path: Path) -> None:
    """A child whose stderr is the 'journal' file, as systemd would set it up."""
    path = tmp_path / "child-stderr"
    code = (
        "import logging; from tjd.daemon.logsetup import configure_logging; "
        "configure_logging('info'); logging.getLogger('tjd.child').warning('hello'); "
        "logging.getLogger('tjd.child').debug('hidden')"
    )
    repo = Path(__file__).resolve().parents[2]
    env = dict(os.environ, PYTHONPATH=str(repo))
    with open(path, "w") as err:
        env["JOURNAL_STREAM"] = _journal_env(path)
        subprocess.run([sys.executable, "-c", code], stderr=err, env=env, check=True, timeout=30)
    assert path.read_text() == "<4>tjd.child: hello\n"
    with open(path, "w") as err:
        env.pop("JOURNAL_STREAM")
        subprocess.run([sys.executable, "-c", code], stderr=err, env=env, check=True, timeout=30)
    text = path.read_text()
    assert TIMESTAMPED.match(text) and text.endswith(" WARNING tjd.child: hello\n")
