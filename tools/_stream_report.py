"""tools/bench_daemon.py's report: the issue's targets judged on a run's rows, and the tables."""

from __future__ import annotations

import math
import statistics
from typing import Any

__all__ = ["STREAM_TARGETS", "median_rows", "print_planning", "print_streams", "verdicts"]


def _key(r: dict[str, Any]) -> tuple[str, ...]:
    return (
        r["scenario"],
        r["realtime"],
        r["publisher"],
        r.get("zenoh", "zenoh"),
        r.get("cpu_latency", "-"),
    )


def median_rows(runs: list[list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """One row per (scenario, realtime, publisher, zenoh, cpu_latency): each number the median
    over the runs (NaN ignored), everything else from the first run; ``runs`` the number of
    runs it is over."""
    out = []
    for first in runs[0]:
        same = [r for run in runs for r in run if _key(r) == _key(first)]
        row = dict(first, runs=len(same))
        for name, value in first.items():
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                values = [r[name] for r in same if not math.isnan(float(r[name]))]
                row[name] = statistics.median(values) if values else float("nan")
        out.append(row)
    return out


#: (scenario, subscriber p99 bound [us] or None, daemon miss fraction bound, zero gaps needed)
STREAM_TARGETS = (
    ("1 kHz, no load", 300, 1e-4, False),
    ("1 kHz, 20 plans/s, recording", 500, 1e-3, True),
    ("2 kHz, no load", None, 1e-4, False),
    ("2 kHz, 20 plans/s, recording", None, 1e-3, True),
)


def _say(label: str, ok: bool, detail: str) -> str:
    return f"  {'MET    ' if ok else 'NOT MET'} {label}: {detail}"


def _stream_verdicts(rows: list[dict[str, Any]]) -> list[str]:
    out = []
    for name, p99_max, miss_max, need_no_gaps in STREAM_TARGETS:
        for r in rows:
            if (
                r["scenario"] != name
                or r["realtime"] != "auto"
                or math.isnan(r["daemon_miss_fraction"])
            ):
                continue
            ok = (
                r["daemon_miss_fraction"] <= miss_max
                and (p99_max is None or r["sub_p99_us"] <= p99_max)
                and (not need_no_gaps or r["gaps"] == 0)
            )
            p99 = f"p99 {r['sub_p99_us']:.0f} us (<= {p99_max}), " if p99_max is not None else ""
            misses = f"misses {100 * r['daemon_miss_fraction']:.3f} % (<= {100 * miss_max:g} %)"
            cpu = r.get("cpu_latency", "-")
            held = "" if cpu == "-" else f", cpu_latency_us {cpu}"
            held += ", zenoh.runtime shared" if r.get("zenoh") == "shared" else ""
            label = f"{name} [{r['policy']}, {r['publisher']}{held}]"
            out.append(_say(label, ok, f"{p99}{misses}, gaps {r['gaps']}"))
    return out


def verdicts(rows: list[dict[str, Any]], rec_cost: dict[str, float]) -> list[str]:
    """The issue's targets, each judged on this run's rows."""
    out = _stream_verdicts(rows)
    for key, cost in rec_cost.items():
        out.append(
            _say(
                f"recording every setpoint at 1 kHz [{key}]",
                cost <= 0.03,
                f"{100 * cost:.1f} % of a core (<= 3 %)",
            )
        )
    for r in rows:
        if r["realtime"] == "off" and not math.isnan(r["daemon_p99_us"]):
            ratio = r["daemon_p99_us"] / max(1.0, r["control_p99_us"])
            out.append(
                _say(
                    f"off, {r['publisher']}, {r['scenario']}: daemon p99 within 2x the bare loop's",
                    ratio <= 2.0,
                    f"daemon {r['daemon_p99_us']:.0f} us vs ctl {r['control_p99_us']:.0f} us "
                    f"({ratio:.1f}x)",
                )
            )
    return out


def print_planning(results: dict[str, Any]) -> None:
    """The plan round trip and throughput, one pair of lines per stream.publisher measured."""
    for planning in results["planning"]:
        rt, tp = planning["round_trip"], planning["throughput"]
        print(
            f"plan round trip (paper task, {rt['status']}; stream.publisher "
            f"{planning['publisher']}): p50 {rt['p50_ms']:.2f} ms, p99 {rt['p99_ms']:.2f} ms "
            f"(planner solve_ms p50 {rt['solve_p50_ms']:.2f})"
        )
        print(
            f"sustained plan queries: {tp['plans_per_s']:.1f} /s with {tp['in_flight']} in "
            f"flight ({tp['errors']} not answered with a plan: {tp['outcomes']})"
        )
        for outcome, message in tp.get("examples", {}).items():
            print(f"  e.g. {outcome}: {message}")


def _us(x: float) -> str:
    return "-" if math.isnan(x) else f"{x:.0f}"


def print_streams(rows: list[dict[str, Any]]) -> None:
    print(
        "setpoint lateness [us] at independent subscribers (arrival - stamp), one SCHED_FIFO "
        "(fifo sub) and one SCHED_OTHER (other sub) at the same time; misses: daemon-counted, "
        "> half a period late"
    )
    print(
        f"  {'scenario':<29} {'rt':>4} {'pub':>7} {'zenoh':>8} {'cpu':>3} {'policy':>6} "
        f"{'load':>4} {'q/s':>5} {'gaps':>4} | {'fifo sub p50/p99/max':>20} | "
        f"{'other sub p50/p99/max':>21} | "
        f"{'misses':>14} {'dmn p99':>7} {'cpu %':>5} | {'ctl p50/p99/max':>16} {'ctl miss':>8}"
    )
    for s in rows:
        misses = (
            "-"
            if math.isnan(s["daemon_miss_fraction"])
            else f"{s['daemon_misses']:.0f} ({100 * s['daemon_miss_fraction']:.3f}%)"
        )
        fifo = f"{_us(s['sub_p50_us'])}/{_us(s['sub_p99_us'])}/{_us(s['sub_max_us'])}"
        other = f"{_us(s['other_p50_us'])}/{_us(s['other_p99_us'])}/{_us(s['other_max_us'])}"
        ctl = f"{_us(s['control_p50_us'])}/{_us(s['control_p99_us'])}/{_us(s['control_max_us'])}"
        cpu = "-" if math.isnan(s["cpu_core_fraction"]) else f"{100 * s['cpu_core_fraction']:.1f}"
        print(
            f"  {s['scenario']:<29} {s['realtime']:>4} {s['publisher']:>7} {s.get('zenoh', ''):>8} "
            f"{s.get('cpu_latency', '-'):>3} "
            f"{(s['policy'] or '?')[6:]:>6} {s.get('load_avg', float('nan')):>4.1f} "
            f"{s['queries_per_s']:>5.1f} {s['gaps']:>4.0f} | {fifo:>20} | {other:>21} | "
            f"{misses:>14} {_us(s['daemon_p99_us']):>7} {cpu:>5} | {ctl:>16} "
            f"{100 * s['control_miss_fraction']:>7.3f}%"
        )
    pol = {r["sub_policy"] for r in rows} | {r["other_policy"] for r in rows}
    print(f"  subscriber policies seen: {', '.join(sorted(pol))}")
    print(
        "  ctl: a bare deadline loop in its own process at the same time, same scheduling "
        "(no Zenoh, no JSON); bare: a bare Zenoh publisher process instead of the daemon;"
    )
    print(
        "  dmn p99: the daemon's own put lateness (Status lateness_us.since_start); cpu: the "
        "daemon's process group (publisher process and planner workers included)."
    )
