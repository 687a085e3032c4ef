"""tjd replay / tjd info on real MCAP recordings made with the real planner."""

from __future__ import annotations

import argparse
import base64
import json
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from conftest import paper

from tjd.core.planner import plan_payload
from tjd.core.task import TaskDefaults
from tjd.core.verify import limit_violations
from tjd.recording import Recorder, read_recording, recording_files
from tjd.replay import defaults_from_config_text, replay_paths

REPO = Path(__file__).resolve().parents[2]
PY = sys.executable
DATA = REPO / "tests" / "data"

CONFIG = (
    "planner:\n  method: sqp\n  budget_ms: 2000\n  max_budget_ms: 5000\n"
    "  weights: {time: 1.0, jerk: 0.02}\n"
)


def record_session(
    directory: Path, tasks: list, bad_payloads: list[bytes] = (), config: str = CONFIG
) -> Path:
    """Plan each task like the daemon does and record task + solution (and unreadable payloads)."""
    defaults = defaults_from_config_text(config)
    t = 1_765_000_000_000_000_000
    with Recorder(directory, metadata={"config": config}) as rec:
        for task in tasks:
            t += 1_000_000
            rec.record("/tjd/task", task, log_time_ns=t)
            sol = plan_payload(task, defaults)
            rec.record("/tjd/solution", sol.to_dict(), log_time_ns=t + 500_000)
        for raw in bad_payloads:
            t += 1_000_000
            sol = plan_payload(raw, defaults)
            rec.record_rejected(raw, sol.error, key="tjd/arm/task", log_time_ns=t)
            rec.record("/tjd/solution", sol.to_dict(), log_time_ns=t + 1)
    (path,) = recording_files(directory)
    return path


def rewrite(src: Path, dst_dir: Path, edit) -> Path:
    """Copy a recording message by message through ``edit(topic, msg) -> msg``."""
    got = read_recording(src)
    with Recorder(dst_dir, metadata=got.metadata) as rec:
        for topic, log_t, pub_t, msg in got.messages:
            rec.record(topic, edit(topic, msg), log_time_ns=log_t, publish_time_ns=pub_t)
    (path,) = recording_files(dst_dir)
    return path


def run_cli(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [PY, "-m", "tjd.cli.replay", *argv], cwd=REPO, capture_output=True, text=True, timeout=120
    )


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("session")
    tasks = [
        paper("paper-w0.02", 0.02),
        paper("paper-w0.5", 0.5),
        {
            "id": "two-joint",
            "joints": ["a", "b"],
            "waypoints": [[0, 0], [1, -1], [2, 0.5]],
            "limits": {"velocity": [2, 2], "acceleration": [4, 4]},
        },
        paper("bad-limit", 0.02, limits={"velocity": [100, -1, 100], "acceleration": [70, 75, 75]}),
    ]
    return record_session(d, tasks, bad_payloads=[b'{"id": "x", oops', b"\xff\xfe"])


def test_unmodified_recording_replays_clean(session: Path) -> None:
    report = replay_paths([session])
    counts = report.counts
    assert report.exit_code == 0, report.format_table()
    assert counts["identical"] == 3
    assert counts["rejected-ok"] == 3  # invalid_value task + 2 unreadable payloads
    assert report.unmatched_solutions == 2  # the task_id-less answers to unreadable payloads
    assert report.worst_objective_diff is not None and abs(report.worst_objective_diff) <= 1e-6
    r = run_cli(str(session))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "identical" in r.stdout and "no regressions" in r.stdout
    j = run_cli(str(session), "--json")
    assert j.returncode == 0
    data = json.loads(j.stdout)
    assert data["exit_code"] == 0 and data["counts"]["identical"] == 3
    assert {c["task_id"] for c in data["cases"] if c["kind"] == "task"} == {
        "paper-w0.02",
        "paper-w0.5",
        "two-joint",
        "bad-limit",
    }


def test_better_recorded_objective_is_a_regression_named(session: Path, tmp_path: Path) -> None:
    def edit(topic: str, msg: dict) -> dict:
        if topic == "/tjd/solution" and msg.get("task_id") == "paper-w0.5":
            msg = dict(msg, objective=msg["objective"] * 0.9)
        return msg

    edited = rewrite(session, tmp_path / "edited", edit)
    r = run_cli(str(edited))
    assert r.returncode == 1, r.stdout + r.stderr
    assert (
        "REGRESSIONS: 1" in r.stdout and "paper-w0.5" in r.stdout and "objective worse" in r.stdout
    )
    report = replay_paths([edited])
    (reg,) = report.regressions
    assert reg.outcome == "worse" and reg.objective_rel_diff == pytest.approx(1 / 0.9 - 1, rel=1e-6)


def test_shorter_recorded_intervals_break_limits_and_regress(session: Path, tmp_path: Path) -> None:
    def edit(topic: str, msg: dict) -> dict:
        if topic == "/tjd/solution" and msg.get("task_id") == "paper-w0.02":
            # a "faster" recorded motion: same knots in 80 % of the time, too fast for the limits
            msg = dict(
                msg,
                intervals=[h * 0.8 for h in msg["intervals"]],
                knot_times=[t * 0.8 for t in msg["knot_times"]],
                knot_accelerations=[[a / 0.64 for a in row] for row in msg["knot_accelerations"]],
                duration=msg["duration"] * 0.8,
                objective=msg["objective"] * 0.8,
            )
        return msg

    report = replay_paths([rewrite(session, tmp_path / "fast", edit)])
    assert report.exit_code == 1
    (reg,) = report.regressions
    assert reg.task_id == "paper-w0.02"
    assert any("recorded solution breaks /limits/" in why for why in reg.reasons), reg.reasons


def test_rejected_task_now_accepted_is_a_regression(session: Path, tmp_path: Path) -> None:
    def edit(topic: str, msg: dict) -> dict:
        if topic == "/tjd/task" and msg.get("id") == "bad-limit":
            msg = json.loads(json.dumps(msg))
            msg["limits"]["velocity"][1] = 95  # now a valid task, recorded as rejected
        if (
            topic == "/tjd/rejected"
            and msg["error"]["code"] == "invalid_json"
            and base64.b64decode(msg["payload_base64"]).startswith(b"{")
        ):
            msg = dict(
                msg,
                payload_base64=base64.b64encode(
                    json.dumps(paper("was-garbage", 0.1)).encode()
                ).decode(),
            )
        return msg

    r = run_cli(str(rewrite(session, tmp_path / "acc", edit)))
    assert r.returncode == 1, r.stdout
    assert "REGRESSIONS: 2" in r.stdout
    assert "bad-limit" in r.stdout and "recorded rejected (invalid_value), now optimal" in r.stdout
    assert "was-garbage" in r.stdout


def test_unreadable_input_exits_2(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not mcap" * 20)
    r = run_cli(str(junk), str(tmp_path / "missing.mcap"))
    assert r.returncode == 2
    assert "junk.mcap" in r.stderr and "missing.mcap" in r.stderr
    assert run_cli(str(tmp_path / "empty-dir-does-not-exist")).returncode == 2


def test_directory_of_rotated_files_and_one_bad_file(session: Path, tmp_path: Path) -> None:
    # a task and its solution in different files (rotation between them) still pair up
    d = tmp_path / "rot"
    got = read_recording(session)
    with Recorder(d, metadata=got.metadata, rotate_bytes=1) as rec:  # a new file per message
        for topic, log_t, pub_t, msg in got.messages:
            rec.record(topic, msg, log_time_ns=log_t, publish_time_ns=pub_t)
    assert len(recording_files(d)) == len(got.messages)
    (d / "zz-broken.mcap").write_bytes(b"garbage!" * 4)
    report = replay_paths([d])
    assert report.counts["identical"] == 3 and report.counts["rejected-ok"] == 3
    assert report.exit_code == 0  # one unreadable file among readable ones is reported, not fatal
    assert [f.path for f in report.files if not f.readable] == [str(d / "zz-broken.mcap")]


def test_defaults_come_from_the_recorded_config(tmp_path: Path) -> None:
    # a task without weights gets them from the recorded planner section
    task = {k: v for k, v in paper("cfg", 0.0).items() if k != "weights"}
    # a budget the solve cannot run out of: 'identical' must not depend on machine speed
    cfg = "planner:\n  budget_ms: 2000\n  weights: {time: 1.0, jerk: 0.3}\n"
    path = record_session(tmp_path / "cfg", [task], config=cfg)
    assert replay_paths([path]).counts["identical"] == 1
    # the same recording replayed with other defaults would differ: prove the config is used
    d = defaults_from_config_text(cfg)
    assert d.weight_jerk == 0.3 and d.weight_time == 1.0 and d.budget_ms == 2000
    assert defaults_from_config_text(None) == TaskDefaults()
    assert defaults_from_config_text('{"planner": {"budget_ms": 5, "unknown": 1}}').budget_ms == 5
    other = rewrite(path, tmp_path / "cfg2", lambda t, m: m)
    meta = read_recording(other).metadata
    assert meta["config"] == cfg


def test_limit_violations_name_joint_and_limit() -> None:
    import numpy as np

    from tjd.core.task import Limits

    lim = Limits(
        velocity=np.array([1.0, 2.0]),
        acceleration=np.array([1.0, 1.0]),
        jerk=None,
        position_min=np.array([-1.0, -1.0]),
        position_max=np.array([1.0, 1.0]),
    )
    peak = {
        "velocity": [1.0, 2.5],
        "acceleration": [0.5, 0.5],
        "jerk": [9.0, 9.0],
        "position_min": [-1.2, 0.0],
        "position_max": [0.0, 1.0],
    }
    probs = limit_violations(peak, lim, ["a", "b"])
    assert [(v.path, v.joint) for v in probs] == [
        ("/limits/velocity/1", "b"),
        ("/limits/position_min/0", "a"),
    ]
    assert str(probs[0]) == "/limits/velocity/1 (b): peak 2.5 > limit 2"
    assert str(probs[1]) == "/limits/position_min/0 (a): reaches -1.2 < limit -1"
    # positions get a rounding allowance on the scale of the motion, velocities a relative one
    peak["position_min"][0] = -1.0 - 5e-9
    assert [v.path for v in limit_violations(peak, lim, ["a", "b"], position_scale=10.0)] == [
        "/limits/velocity/1"
    ]


_CRASH_SCRIPT = textwrap.dedent("""
    import sys, time, json
    from tjd.recording import Recorder
    from tjd.core.planner import plan_payload
    rec = Recorder(sys.argv[1], flush_seconds=0.2, metadata={"config": ""})
    print(rec.current_file, flush=True)
    i, ready = 0, False
    while True:
        if not ready and rec.written >= 40:  # 20 tasks with their solutions handed to the writer
            print("ready", flush=True)
            ready = True
        task = {"id": f"crash-{i}", "joints": ["a", "b"], "waypoints": [[0, 0], [1, -1], [2, 0.5]],
                "limits": {"velocity": [2, 2], "acceleration": [4, 4]},
                "weights": {"time": 1.0, "jerk": 0.01 * (i % 7)}, "budget_ms": 2000}
        now = time.time_ns()
        rec.record("/tjd/task", task, log_time_ns=now)
        rec.record("/tjd/solution", plan_payload(task).to_dict(), log_time_ns=time.time_ns())
        i += 1
""")


def _messages_on_disk(path: Path) -> int:
    """How many messages a reader recovers from ``path`` now (0 while not readable yet)."""
    try:
        return len(read_recording(path).messages)
    except Exception:  # a chunk half written as we read: not yet
        return 0


def test_replay_reads_a_file_cut_by_kill_9(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [PY, "-c", _CRASH_SCRIPT, str(tmp_path / "c")], stdout=subprocess.PIPE, cwd=REPO, text=True
    )
    try:
        path = Path(proc.stdout.readline().strip())
        # However slow the machine: 20 tasks handed to the writer, and on disk, before the kill.
        assert proc.stdout.readline().strip() == "ready"
        deadline = time.monotonic() + 60
        while _messages_on_disk(path) < 40 and time.monotonic() < deadline:
            time.sleep(0.05)
        proc.kill()
        proc.wait(5)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        proc.stdout.close()
    got = read_recording(path)
    assert got.recovered
    r = run_cli(str(path))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "cut short" in r.stdout and "recovered" in r.stdout
    j = json.loads(run_cli(str(path), "--json").stdout)
    assert j["files"][0]["recovered"] and j["files"][0]["messages"] == len(got.messages)
    assert j["counts"]["identical"] >= 5 and j["regressions"] == 0
    assert j["unmatched_tasks"] <= 1  # at most the task whose solution the crash took


def test_info_cli(session: Path, capsys) -> None:
    from tjd.cli import info as cli_info

    p = argparse.ArgumentParser()
    cli_info.add_arguments(p)
    assert cli_info.main(p.parse_args([str(session)])) == 0
    out = capsys.readouterr().out
    assert "/tjd/solution" in out and "tjd.Solution" in out and "finished" in out
    assert cli_info.main(p.parse_args([str(session), "--json"])) == 0
    d = json.loads(capsys.readouterr().out)
    counts = {t["topic"]: t["messages"] for t in d["topics"]}
    assert (
        counts["/tjd/task"] == 4 and counts["/tjd/solution"] == 6 and counts["/tjd/rejected"] == 2
    )
    assert d["tjd_version"] and d["recovered"] is False and d["duration_s"] > 0
    bad = session.parent / "bad.mcap"
    bad.write_bytes(b"x" * 100)
    assert cli_info.main(p.parse_args([str(bad)])) == 2


def test_committed_fixtures_replay_clean() -> None:
    files = sorted(DATA.glob("*.mcap"))
    if not files:
        pytest.skip("no fixtures in tests/data yet (tools/make_fixture.py)")
    for f in files:
        assert f.stat().st_size < 1 << 20
    # The M=50 fixture task was cut by its budget (status feasible): its answer
    # depends on the machine's speed. Three times the budget and 5 % slack keep
    # a loaded CI machine from failing it; converged tasks are held to rtol.
    report = replay_paths(files, budget_scale=3.0, feasible_rtol=0.05)
    assert report.exit_code == 0, report.format_table()
    assert not any(f.recovered for f in report.files)
    assert report.counts["identical"] + report.counts["better"] >= 5
    assert report.counts["rejected-ok"] >= 1


def test_feasible_rtol_only_loosens_budget_cut_answers(tmp_path: Path) -> None:
    # a budget too small for any iteration: the closed-form fallback, "feasible", reproducible
    cut = dict(paper("cut", 0.02), budget_ms=0.001)
    path = record_session(tmp_path / "s", [cut, paper("converged", 0.02)])
    assert [
        m["status"] for t, _, _, m in read_recording(path).messages if t == "/tjd/solution"
    ] == ["feasible", "optimal"]

    def edit(topic: str, msg: dict) -> dict:  # both recorded objectives 2 % better than reachable
        if topic == "/tjd/solution":
            msg = dict(msg, objective=msg["objective"] / 1.02)
        return msg

    edited = rewrite(path, tmp_path / "e", edit)
    strict = replay_paths([edited])
    assert sorted(r.task_id for r in strict.regressions) == ["converged", "cut"]
    loose = replay_paths([edited], feasible_rtol=0.05)
    assert [r.task_id for r in loose.regressions] == ["converged"]
    (cut_case,) = [c for c in loose.cases if c.task_id == "cut"]
    assert cut_case.outcome == "worse" and "within --feasible-rtol" in cut_case.reasons[0]
    r = run_cli(str(edited), "--feasible-rtol", "0.05")
    assert r.returncode == 1 and "converged" in r.stdout
