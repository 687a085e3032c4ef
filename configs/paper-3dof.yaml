# The paper's 3-DOF glass-substrate handling robot (Tables 1-2), in degrees.
# Table 2 gives no jerk limits although eq. (9) has them (docs/errata.md); we use
# 400 deg/s^3 for every joint, and min_interval 0.05 s so that the
# w_jerk = 0 case stays well posed.
id: paper-3dof
joints: [j1, j2, j3]
waypoints:            # deg; the two virtual knots are inserted by the planner
  - [120, -10, 0]
  - [90, 60, -20]
  - [45, 40, 30]
  - [0, 100, 70]
limits:
  velocity: [100, 95, 100]        # deg/s
  acceleration: [70, 75, 75]      # deg/s^2
  jerk: [400, 400, 400]           # deg/s^3
weights:
  time: 1.0
  jerk: 0.02                      # K_J / K_T of the paper's Fig. 2(a)
min_interval: 0.05                # s
method: sqp
budget_ms: 1000
