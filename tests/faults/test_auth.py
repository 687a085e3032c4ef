"""Who may talk to it: Zenoh user/password authentication via ``zenoh.config_file``.

The daemon gets a Zenoh JSON5 file with ``transport/auth/usrpwd`` and a
``dictionary_file`` (``user:password`` lines). A client with a matching
user/password in its own Zenoh file reaches ``<prefix>/plan`` and
``<prefix>/task``; one without credentials, or with a wrong password, cannot:
in client mode its session does not open, in peer mode it opens but nothing
of the daemon's is reachable (no liveliness token, no plan reply, its task
puts never arrive).
"""

from __future__ import annotations

import json
import queue
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.integration._support import quick_task
from tjd.client import Client, ClientError

from .conftest import free_port, fresh_status, write_json

pytestmark = pytest.mark.integration

OK = ("optimal", "feasible")


def _daemon_config(tmp: Path, endpoint: str) -> Path:
    """The daemon's Zenoh file: accept only peers/clients listed in the dictionary."""
    (tmp / "zenoh-users.txt").write_text("robot-cell:s3cret-cell\noperator:op-pass\n")
    return write_json(
        tmp / "zenoh-daemon.json5",
        {
            "mode": "peer",
            "listen": {"endpoints": [endpoint]},
            # A config_file replaces tjd's zenoh defaults: scouting must be switched off here.
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            "transport": {"auth": {"usrpwd": {"dictionary_file": str(tmp / "zenoh-users.txt")}}},
        },
    )


def _client_config(tmp: Path, name: str, user: str, password: str) -> Path:
    return write_json(
        tmp / f"zenoh-{name}.json5",
        {
            "scouting": {"multicast": {"enabled": False}},
            "transport": {"auth": {"usrpwd": {"user": user, "password": password}}},
        },
    )


def test_usrpwd_auth_admits_only_clients_with_credentials(daemon_factory, tmp_path: Path) -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    zconf = _daemon_config(tmp_path, endpoint)
    d, _ = daemon_factory(
        port=port,
        ready=False,
        zenoh_sets=[f"zenoh.config_file={zconf}"],
        sets=["stream.initial_position=[0,0]"],
    )
    d.wait_listening()
    good_conf = _client_config(tmp_path, "good", "operator", "op-pass")
    bad_conf = _client_config(tmp_path, "bad", "operator", "wrong")

    with Client(endpoint, config_file=str(good_conf)) as good:
        d.wait_ready(good)  # liveliness token seen, plan queryable answers
        sol = good.plan(quick_task("auth-ok", [[0, 0], [10, 10]]), timeout_s=10)
        assert sol["status"] in OK and sol["task_id"] == "auth-ok", sol
        # Execute once: from now on the daemon streams setpoints (hold after the move).
        sol = good.execute(quick_task("auth-exec", [[0, 0], [10, 10]]), timeout_s=10)
        assert sol["status"] in OK and isinstance(sol["start_stamp_ns"], int), sol
        with good.subscribe_setpoints() as sps:
            assert sps.get(2.0)["seq"] >= 0  # streaming, for those allowed to listen
        st0 = fresh_status(good, time.time_ns())

        # Client mode: the session itself is refused, with and without a (wrong) password.
        for conf in (None, str(bad_conf)):
            with pytest.raises(ClientError, match="cannot open a Zenoh session"):
                Client(endpoint, config_file=conf).close()

        # Peer mode opens regardless (peers do not fail on an unreachable endpoint),
        # but the transport is refused: nothing of the daemon is reachable.
        with Client(endpoint, mode="peer") as intruder:
            assert not intruder.wait_alive(1.0), "liveliness token visible without credentials"
            with pytest.raises(ClientError):
                intruder.plan(quick_task("auth-intruder", [[0, 0], [10, 10]]), timeout_s=1.0)
            intruder.put_task(quick_task("auth-intruder-task", [[0, 0], [10, 10]]))
            with intruder.subscribe_setpoints() as sps, pytest.raises(queue.Empty):
                sps.get(0.5)
        with Client(endpoint, config_file=str(bad_conf), mode="peer") as intruder:
            with pytest.raises(ClientError):
                intruder.plan(quick_task("auth-wrong-password", [[0, 0], [10, 10]]), timeout_s=1.0)
            intruder.put_task(quick_task("auth-wrong-password-task", [[0, 0], [10, 10]]))

        # The authenticated client still works, and the intruders' puts never arrived.
        sol = good.execute(quick_task("auth-exec-2", [[10, 10], [0, 0]]), timeout_s=10)
        assert sol["status"] in OK and isinstance(sol["start_stamp_ns"], int), sol
        st = fresh_status(
            good, time.time_ns(), until=lambda s: s["tasks_received"] >= st0["tasks_received"] + 1
        )
        assert st["tasks_received"] == st0["tasks_received"] + 1, (st0, st)

    # The CLI client: `tjd send --zenoh-config` carries the credentials.
    task_file = tmp_path / "auth-cli.json"
    task_file.write_text(json.dumps(quick_task("auth-cli", [[0, 0], [5, 5]])))
    send = [
        sys.executable,
        "-m",
        "tjd",
        "send",
        str(task_file),
        "--plan-only",
        "--json",
        "--connect",
        endpoint,
        "--timeout",
        "5",
    ]
    ok = subprocess.run(
        [*send, "--zenoh-config", str(good_conf)], capture_output=True, text=True, timeout=60
    )
    assert ok.returncode == 0 and json.loads(ok.stdout)["task_id"] == "auth-cli", (
        ok.stdout + ok.stderr
    )
    refused = subprocess.run(send, capture_output=True, text=True, timeout=60)
    assert refused.returncode != 0 and "auth-cli" not in refused.stdout
    assert d.terminate() == 0, d.log()
