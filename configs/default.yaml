# tjd daemon configuration: the defaults. Every key is optional in a user
# file (`tjd run --config FILE`); `--set dotted.key=value` overrides one key
# (the value is read as a YAML scalar or flow list, e.g. `--set stream.rate_hz=1000`,
# `--set zenoh.listen=[tcp/127.0.0.1:7448]`). Unknown keys are errors.

# Key prefix: tjd/<robot> (letters, digits, '_', '-', '.').
robot: arm

zenoh:
  # peer | client | router
  mode: peer
  listen: [tcp/127.0.0.1:7447]
  connect: []
  multicast_scouting: false
  # Optional Zenoh JSON5 config file (TLS, authentication, access control).
  # When set, that file is the base, and tjd applies mode / listen / connect /
  # multicast_scouting on top of it ONLY for the keys that your tjd config
  # file or a --set gives explicitly; the defaults above do not override it.
  config_file: null
  # How Zenoh's own threads are arranged (its ZENOH_RUNTIME, read once per
  # process, before the first session): shared | zenoh. `shared` runs Zenoh's
  # receive and accept tasks on its app runtime, the one whose reactor owns the
  # sockets: each received message wakes one thread instead of two or three
  # (tools/bench_daemon.py --zenoh-runtime shared zenoh: with
  # stream.publisher: process, whose setpoints the daemon receives and routes,
  # the subscriber's p50 60-90 us and p99 100-250 us lower; no change beyond
  # noise with thread). `zenoh`: Zenoh's own defaults. A ZENOH_RUNTIME set in
  # the environment wins over both (the log says so). Default zenoh: with
  # shared, tests/faults/test_slow_subscriber.py saw seq gaps at the healthy
  # subscriber in 4 of 16 runs (0 of 15 with zenoh), not yet understood.
  runtime: zenoh

planner:
  method: sqp            # sqp | ga
  budget_ms: 250         # default per-task budget [ms]: 20x the paper task's median here
  max_budget_ms: 2000    # largest budget a task may ask for [ms]
  weights:
    time: 1.0
    jerk: 0.02
  min_interval: 0.01     # lower bound on every knot interval [s] (free knots: a piece's share)
  max_joints: 32
  max_waypoints: 1000
  max_payload_bytes: 1048576
  workers: 1             # planner worker processes (spawned)
  # Admission: a task or plan query whose expected queue wait (every job ahead
  # using its whole budget, shared over the workers) plus its own budget
  # exceeds this is answered `busy` at once [ms]; >= max_budget_ms.
  max_wait_ms: 5000
  # Free knots in each gap between consecutive waypoints, positions chosen by
  # the optimiser (0 = the paper's model); a task's `free_knots` overrides it.
  free_knots: 0
  max_knots: 4000        # cap on all knots: waypoints + 2 virtual + free
  # A worker builds a new shape's solver between jobs when a plan's budget could
  # not pay for it; one still building after max(this, 10 x its estimate) [s] is
  # killed and replaced (Status planner_build_timeouts).
  build_timeout_s: 30

stream:
  rate_hz: 500           # setpoint rate [Hz], 1..2000
  idle: hold             # hold | silent
  start_tolerance: 1.0e-6  # queue mode: |first waypoint - commanded position| allowed [task units]
  queue_max: 16          # tasks waiting (planning or queued) beyond which tasks get `busy`
  initial_position: null # list of N numbers, or null: the first task defines it
  handover_s: 0.05       # replace mode: hand-over this far in the future [s]
  # Health: more than this fraction of setpoints missing their deadline over
  # the last 5 s makes the daemon unhealthy (logged with the cause, Status
  # stream_unhealthy, no systemd watchdog ping). 1 = never.
  max_late_fraction: 0.01
  # auto: the setpoint thread runs SCHED_FIFO when the OS allows it (root,
  # CAP_SYS_NICE or LimitRTPRIO=), else SCHED_OTHER, and says so in the log and
  # Status; on: SCHED_FIFO or the daemon does not start; off: SCHED_OTHER.
  # With SCHED_FIFO the daemon's other threads run SCHED_FIFO 1 (a thread
  # holding the interpreter lock is not preempted by ordinary processes);
  # planner workers stay SCHED_OTHER, niced.
  realtime: auto
  realtime_priority: 40  # SCHED_FIFO priority of the setpoint thread, 1..99
  # Who puts the setpoints on Zenoh (the log and Status scheduling.publisher
  # and .reason say who, and why):
  # process: a dedicated spawned process with its own Zenoh session (a client
  # of this daemon's), fed encoded setpoints a quarter of handover_s (at most
  # 20 ms) ahead of their deadlines, so no other thread of the daemon can hold
  # them up (SCHED_FIFO, memory locked, no garbage collector), at the cost of
  # one more hop and about 30 % of a core; the daemon falls back to its thread
  # (and says why) when it cannot connect.
  # thread: the daemon's own setpoint thread, which shares Python's interpreter
  # with the recorder and the plan traffic.
  # auto: process when the stream may run SCHED_FIFO (stream.realtime auto or
  # on, and permitted) and the daemon has at least 2 CPUs, else thread. Under
  # 20 plans/s and recording at 1 kHz the process missed no setpoint where the
  # thread missed 0.5-1 % (tools/bench_daemon.py, the README's table); without
  # SCHED_FIFO it does no better.
  publisher: auto
  # null: leave CPU idle states alone. A number [us]: while the daemon runs it
  # holds /dev/cpu_dma_latency at that value (the kernel's PM QoS request,
  # system-wide; needs root, else logged and ignored): CPUs wake from idle
  # within it. 0 makes idle CPUs poll instead of halting: every hop of a
  # setpoint (publisher -> Zenoh's sender -> subscriber) wakes a thread on a
  # CPU that may be idle, and on a VM a halted CPU wakes through the
  # hypervisor (tools/bench_daemon.py, bare floor at 1 kHz: FIFO subscriber
  # p50/p99 221/486 -> 104/290 us).
  # Costs idle cores' power (they spin).
  cpu_latency_us: null

recording:
  enabled: true
  dir: ./recordings
  flush_seconds: 1.0
  rotate_bytes: 67108864
  rotate_seconds: 3600
  max_total_bytes: 1073741824
  setpoint_every: 1      # record every n-th setpoint; 0 = none
  # Messages kept in memory: waiting for the writer, or, after an I/O error
  # (full disk, unwritable dir), for a writable file (retried every 0.5 s).
  # Beyond it messages are lost, counted per topic in Status recording_lost.
  queue_max: 100000

log:
  level: info            # debug | info | warning | error
