"""tools/bench_daemon.py's report: the issue's targets judged on a run's rows, and the tables."""

from __future__ import annotations

from typing import Any

__all__ = ["STREAM_TARGETS", "print_planning", "print_streams", "verdicts"]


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
        for pub in ("process", "thread"):
            r = next(
                (
                    r
                    for r in rows
                    if r["scenario"] == name and r["realtime"] == "auto" and r["publisher"] == pub
                ),
                None,
            )
            if r is None:
                continue
            ok = (
                r["daemon_miss_fraction"] <= miss_max
                and (p99_max is None or r["sub_p99_us"] <= p99_max)
                and (not need_no_gaps or r["gaps"] == 0)
            )
            p99 = f"p99 {r['sub_p99_us']:.0f} us (<= {p99_max}), " if p99_max is not None else ""
            misses = f"misses {100 * r['daemon_miss_fraction']:.3f} % (<= {100 * miss_max:g} %)"
            out.append(
                _say(f"{name} [{r['policy']}, {pub}]", ok, f"{p99}{misses}, gaps {r['gaps']}")
            )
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
        if r["realtime"] == "off":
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
    rt, tp = results["round_trip"], results["throughput"]
    print(
        f"plan round trip (paper task, {rt['status']}): p50 {rt['p50_ms']:.2f} ms, "
        f"p99 {rt['p99_ms']:.2f} ms (planner solve_ms p50 {rt['solve_p50_ms']:.2f})"
    )
    print(
        f"sustained plan queries: {tp['plans_per_s']:.1f} /s with {tp['in_flight']} in flight "
        f"({tp['errors']} errors)"
    )


def print_streams(rows: list[dict[str, Any]]) -> None:
    head = (
        f"  {'scenario':<29} {'rt':>4} {'pub':>7} {'policy':>6} {'q/s':>5} {'samples':>7} "
        f"{'gaps':>4} {'p50':>6} {'p99':>7} {'max':>8} {'misses':>14} {'dmn p99':>7} "
        f"{'cpu %':>5} | {'ctl p50':>7} {'ctl p99':>7} {'ctl max':>8}"
    )
    print(
        "setpoint lateness [us] at an independent subscriber (arrival - stamp); "
        "misses: daemon-counted, > half a period late"
    )
    print(head)
    for s in rows:
        misses = f"{s['daemon_misses']} ({100 * s['daemon_miss_fraction']:.3f}%)"
        print(
            f"  {s['scenario']:<29} {s['realtime']:>4} {s['publisher']:>7} "
            f"{(s['policy'] or '?')[6:]:>6} {s['queries_per_s']:>5.1f} {s['samples']:>7} "
            f"{s['gaps']:>4} {s['sub_p50_us']:>6.0f} {s['sub_p99_us']:>7.0f} "
            f"{s['sub_max_us']:>8.0f} {misses:>14} {s['daemon_p99_us']:>7.0f} "
            f"{100 * s['cpu_core_fraction']:>5.1f} | {s['control_p50_us']:>7.0f} "
            f"{s['control_p99_us']:>7.0f} {s['control_max_us']:>8.0f}"
        )
    print(
        "  ctl: a bare deadline loop in its own process at the same time, same scheduling "
        "(no Zenoh, no JSON);"
    )
    print("  dmn p99: the daemon's own wake-up lateness (Status lateness_us.since_start).")
