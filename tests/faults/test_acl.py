"""Who may publish the stream: the shipped configs/zenoh-acl.json5 on a real daemon.

With the ACL, put on ``<prefix>/setpoint`` or ``<prefix>/solution`` from any
other session (client or peer mode, connected to the daemon) never reaches a
subscriber, while the daemon's own setpoints and Solutions do and tasks from
anyone are still executed. Without it (the control) the forged messages
arrive: the test can tell the difference.
"""

from __future__ import annotations

import json
import time
from typing import Any

import pytest
import zenoh

from tests.integration._support import ROOT, wait_idle

from .conftest import free_port, round_trip_task

pytestmark = pytest.mark.integration

FORGED = {
    "seq": 0,
    "stamp_ns": 1,
    "task_id": "forged",
    "t": 0.0,
    "joints": ["j1", "j2"],
    "position": [99.0, 99.0],
    "velocity": [0.0, 0.0],
    "acceleration": [0.0, 0.0],
}


def _session(endpoint: str, mode: str) -> Any:
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    c.insert_json5("connect/endpoints", json.dumps([endpoint]))
    c.insert_json5("scouting/multicast/enabled", "false")
    if mode == "peer":
        c.insert_json5("listen/endpoints", "[]")
    return zenoh.open(c)


@pytest.mark.parametrize("acl", [True, False], ids=["acl", "control-without-acl"])
def test_only_the_daemon_publishes_setpoints_and_solutions(daemon_factory, acl: bool) -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    zsets = [f"zenoh.listen=[{endpoint}]"]
    if acl:
        zsets.append(f"zenoh.config_file={ROOT / 'configs' / 'zenoh-acl.json5'}")
    _d, client = daemon_factory(port=port, zenoh_sets=zsets, sets=["stream.initial_position=[0,0]"])
    evil = [_session(endpoint, "client"), _session(endpoint, "peer")]
    sps = client.subscribe_setpoints()
    sols = client.subscribe_solutions()
    try:
        time.sleep(0.5)  # the forgers' declarations settle
        for s in evil:
            for i in range(20):
                s.put(f"{client.prefix}/setpoint", json.dumps(dict(FORGED, seq=i)))
            s.put(
                f"{client.prefix}/solution", json.dumps({"task_id": "forged", "status": "optimal"})
            )
        # A task from a forger is still a task: executed, its Solution from the daemon.
        evil[0].put(
            f"{client.prefix}/task",
            json.dumps(round_trip_task("from-anyone", [2.0, -2.0])),
            encoding=zenoh.Encoding.APPLICATION_JSON,
        )
        deadline = time.monotonic() + 10
        got_sols: list[dict[str, Any]] = []
        while time.monotonic() < deadline and not any(
            s.get("task_id") == "from-anyone" for s in got_sols
        ):
            try:
                got_sols.append(sols.get(0.2))
            except Exception:
                pass
        wait_idle(client)
        time.sleep(0.3)
        got_sols += sols.drain()
        got_sps = sps.drain()
    finally:
        sps.close()
        sols.close()
        for s in evil:
            s.close()
    forged_sps = [sp for sp in got_sps if sp.get("task_id") == "forged"]
    forged_sols = [s for s in got_sols if s.get("task_id") == "forged"]
    real = [s for s in got_sols if s.get("task_id") == "from-anyone"]
    assert len(real) == 1 and real[0]["status"] in ("optimal", "feasible"), got_sols
    assert any(sp.get("task_id") == "from-anyone" for sp in got_sps), (
        "the daemon's own setpoints arrive"
    )
    if acl:
        assert forged_sps == [] and forged_sols == [], (len(forged_sps), forged_sols)
    else:
        assert len(forged_sps) == 40 and len(forged_sols) == 2, (len(forged_sps), len(forged_sols))
