"""Every `tjd` command turns a user's mistake into one line naming it, exit 2, no traceback.

Real subprocesses, as a user runs them. Daemon-facing cases use a free loopback
port (never 7447: a demo may run there at the same time).
"""

from __future__ import annotations

import io
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import run_each

from tests.integration._support import free_port

ROOT = Path(__file__).resolve().parents[2]
PAPER = str(ROOT / "configs" / "paper-3dof.yaml")


def tjd(*args: str, cwd: Path, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "tjd", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
        stdin=subprocess.DEVNULL,
    )


def tjd_each(
    argvs: list[list[str]], cwd: Path, timeout: float = 60
) -> list[subprocess.CompletedProcess]:
    """:func:`tjd` for each of ``argvs``, side by side (conftest.run_each)."""
    return run_each([[sys.executable, "-m", "tjd", *argv] for argv in argvs], cwd, timeout)


@pytest.fixture
def files(tmp_path: Path) -> Path:
    (tmp_path / "list.yaml").write_text("- a\n- b\n")
    (tmp_path / "empty.yaml").write_text("")
    (tmp_path / "syntax.yaml").write_text("id: x\njoints: [a\nwaypoints: 1\n")
    (tmp_path / "syntax.json").write_text('{"id": "x",\n "joints": }')
    (tmp_path / "neg.yaml").write_text(
        Path(PAPER).read_text().replace("velocity: [100, 95, 100]", "velocity: [100, -95, 100]")
    )
    (tmp_path / "not.mcap").write_bytes(b"not an mcap file at all")
    (tmp_path / "nothing-here").mkdir()
    return tmp_path


# (command line, words the one line must contain)
CASES = [
    (["plan", "list.yaml"], ["list.yaml", "list", "mapping"]),
    (["plan", "empty.yaml"], ["empty.yaml", "empty"]),
    (["plan", "syntax.yaml"], ["syntax.yaml", "line 3", "column 10"]),
    (["plan", "syntax.json"], ["syntax.json", "line 2"]),
    (["plan", "missing.yaml"], ["missing.yaml", "No such file"]),
    (["plan", "neg.yaml"], ["/limits/velocity/1", "> 0"]),
    (["plan", PAPER, "--set", "weights"], ["weights", "key=value"]),
    (["send", "list.yaml"], ["list.yaml", "mapping"]),
    (["send", "empty.yaml"], ["empty.yaml", "empty"]),
    (["send", "syntax.yaml"], ["syntax.yaml", "line 3"]),
    (["send", "missing.yaml"], ["missing.yaml", "No such file"]),
    (["send", PAPER, "--connect", "localhost"], ["--connect", "localhost", "tcp/127.0.0.1:7447"]),
    (["send", PAPER, "--connect", "tcp/127.0.0.1:99999"], ["99999", "port"]),
    (["send", PAPER, "--zenoh-config", "missing.json5"], ["missing.json5"]),
    (["replay", "missing.mcap"], ["missing.mcap", "No such file"]),
    (["replay", "not.mcap"], ["not.mcap", "not an MCAP file"]),
    (["replay", "nothing-here"], ["nothing-here", "no *.mcap"]),
    (["replay", "--rtol", "-1", str(ROOT / "tests" / "data")], ["rtol", ">= 0"]),
    (["info", "missing.mcap"], ["missing.mcap", "No such file"]),
    (["info", "not.mcap"], ["not.mcap", "not an MCAP file"]),
    (["plot", PAPER, "--out", "no-such-dir/x.png"], ["no-such-dir", "does not exist"]),
    (["plot", "list.yaml"], ["list.yaml", "mapping"]),
    (["plot", "missing.yaml"], ["missing.yaml", "No such file"]),
    (["plot", "missing.mcap"], ["missing.mcap"]),
    (["plot", "not.mcap"], ["not.mcap"]),
    (["run", "--config", "missing.yaml"], ["missing.yaml", "No such file"]),
    (["run", "--config", "list.yaml"], ["list.yaml", "mapping"]),
    (["run", "--config", "syntax.yaml"], ["syntax.yaml", "line 3", "column 10"]),
    (["run", "--set", "stream.rate_hz=fast"], ["stream.rate_hz"]),
    (
        ["run", "--set", "zenoh.listen=[tcp/127.0.0.1:99999]", "--set", "recording.dir=rec"],
        ["zenoh.listen[0]", "99999"],
    ),
    (
        ["run", "--set", "zenoh.listen=[127.0.0.1:7447]", "--set", "recording.dir=rec"],
        ["zenoh.listen[0]", "tcp/"],
    ),
    (["demo", "--dir", "empty.yaml/rec"], ["--dir", "empty.yaml/rec"]),
    (["demo", "--plot", "no-such-dir/x.png"], ["--plot", "does not exist"]),
    (["demo", "--rate-hz", "-5"], ["--rate-hz", "stream.rate_hz"]),
]


@pytest.mark.parametrize(
    "argv,words", CASES, ids=[" ".join(Path(a).name for a in c[0]) for c in CASES]
)
def test_a_mistake_is_one_line_and_exit_2(
    files: Path, argv: list[str], words: list[str], monkeypatch, capsys
) -> None:
    # In-process for speed (the subprocess tests below run the real command): an
    # exception escaping main() is what would print a traceback.
    from tjd.cli import main

    monkeypatch.chdir(files)
    monkeypatch.setattr(sys, "stdin", io.StringIO(""))
    code = main(argv)
    out = capsys.readouterr()
    what = f"tjd {' '.join(argv)}\nstdout: {out.out}\nstderr: {out.err}"
    assert code == 2, what
    assert ".rs:" not in out.err, what
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"tjd {argv[0]}: "), what
    assert out.out == "", what
    for word in words:
        assert word in lines[0], f"{word!r} missing: {what}"
    assert not (files / "rec").exists(), "a daemon that could not start left a recording directory"


def test_a_mistake_from_the_shell_has_no_traceback(files: Path) -> None:
    argvs = [
        ["send", "list.yaml"],
        ["plot", PAPER, "--out", "no-such-dir/x.png"],
        ["demo", "--dir", "empty.yaml/x"],
    ]
    for out in tjd_each(argvs, cwd=files):
        assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
        assert len(out.stderr.strip().splitlines()) == 1 and out.stdout == "", out.stderr


def test_a_missing_task_file_is_not_invalid_json(files: Path) -> None:
    for out in tjd_each([[command, "missing.yaml"] for command in ("plan", "send", "plot")], files):
        assert (
            out.returncode == 2 and "invalid_json" not in out.stderr and "cannot read" in out.stderr
        ), out.stderr


def test_send_without_a_daemon_names_the_endpoint_and_what_to_do(files: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"  # nothing listens there
    out = tjd("send", PAPER, "--connect", endpoint, cwd=files)
    assert out.returncode == 1, out.stderr  # no answer (README: exit 1), not a mistake in the input
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.stderr and ".rs" not in out.stderr, out.stderr
    assert endpoint in lines[0] and "tjd run" in lines[0] and "--connect" in lines[0], lines


def test_run_on_a_port_in_use_says_so_and_leaves_no_recording(files: Path) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        endpoint = f"tcp/127.0.0.1:{busy.getsockname()[1]}"
        out = tjd(
            "run", "--set", f"zenoh.listen=[{endpoint}]", "--set", "recording.dir=rec", cwd=files
        )
    assert out.returncode == 1, out.stderr
    assert "Traceback" not in out.stderr and ".rs:" not in out.stderr, out.stderr
    (line,) = [ln for ln in out.stderr.splitlines() if "cannot run" in ln]
    assert endpoint.removeprefix("tcp/") in line and "in use" in line and "zenoh.listen" in line, (
        line
    )
    assert not list(files.glob("rec/*.mcap")), "a daemon that could not start left a recording"
