# /etc/tjd/config.yaml: tjd daemon configuration for the systemd unit
# (tools/systemd/tjd.service runs `tjd run --config /etc/tjd/config.yaml`).
#
# Install: install -D -m 0644 configs/etc-tjd-config.yaml /etc/tjd/config.yaml
# After editing, `systemctl reload tjd` (SIGHUP) applies what can change live
# (planner.*, log.level, recording.setpoint_every); everything else (robot,
# zenoh, stream, the rest of recording) needs `systemctl restart tjd`.
# Any key can also be overridden on the command line: --set planner.budget_ms=50

# Robot name: every key expression is tjd/<robot>/... (plan, task, solution,
# setpoint, status, alive).
robot: arm

zenoh:
  # peer: the daemon is itself a Zenoh peer that clients connect to;
  # client: it connects to a Zenoh router (zenohd) listed in `connect`.
  mode: peer
  # Endpoints to listen on. The unit allows loopback only (IPAddressAllow=
  # localhost); listening on other addresses needs a drop-in widening it.
  listen:
    - tcp/127.0.0.1:7447
  # Routers or peers to connect to, e.g. tcp/10.0.0.2:7447.
  connect: []
  # Optional Zenoh JSON5 config file (TLS, authentication, access control),
  # applied as is; null for none. Keep it under /etc/tjd/ (readable by the
  # service) and its keys under /etc/tjd/ too, mode 0640.
  config_file: null

planner:
  # Default method for tasks that do not name one: sqp (gradient-based) or
  # ga (the paper's genetic algorithm).
  method: sqp
  # Default planning budget per task in [ms]; the best feasible solution by
  # then is returned (status "feasible" when the budget cut it short).
  budget_ms: 250
  # Objective: time * duration [s] + jerk * sum_j max_t |jerk_j| [u/s^3].
  weights:
    time: 1.0
    jerk: 0.02
  # Lower bound on every knot interval in [s].
  min_interval: 0.01

stream:
  # Setpoint rate in [Hz] on tjd/<robot>/setpoint.
  rate_hz: 100
  # While no task runs: hold (publish the last position, zero velocity and
  # acceleration) or silent (publish nothing).
  idle: hold
  # SCHED_FIFO for the setpoint thread: auto uses it when permitted (the unit's
  # LimitRTPRIO=40 permits priority <= 40) and logs which scheduling it got;
  # "on" refuses to start without it; "off" never asks. Quote on/off: YAML.
  realtime: auto
  realtime_priority: 40
  # Who puts the setpoints: auto uses a dedicated publisher process (its own
  # Zenoh session; about 30 % of a core) when the stream gets SCHED_FIFO, as
  # the unit permits, and 2 or more CPUs are there, else the daemon's own
  # thread; process or thread to choose. Under plan load the process missed
  # no setpoint at 1 kHz where the thread missed 0.5 % (README, Daemon).
  publisher: auto

recording:
  enabled: true
  # The unit's StateDirectory=tjd makes /var/lib/tjd writable by the service
  # (and only it); recordings go below it.
  dir: /var/lib/tjd/recordings
  # A crash loses at most this much recording, in [s].
  flush_seconds: 1.0
  # Start a new file after this many bytes (256 MiB) ...
  rotate_bytes: 268435456
  # ... or after this many seconds (1 h), whichever comes first.
  rotate_seconds: 3600
  # Delete the oldest files beyond this total (10 GiB).
  max_total_bytes: 10737418240
  # Record every n-th setpoint: 1 = all, 0 = none.
  setpoint_every: 1

log:
  # debug, info, warning, error or critical. Under systemd the level shows in
  # the journal (journalctl -u tjd -p warning).
  level: info
