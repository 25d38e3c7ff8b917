# Your own crane's test move for cfstream identify (docs/commissioning.md): 0.5 m
# bang-coast-bang capped at 0.24 m/s, so each acceleration lasts 0.6 s, half the 1.2 s period
# of the faster sway mode (5.22 rad/s), and swings it most; then 60 s at rest, logged, for the
# free swing. Uncapped (0.45 m/s, 1.12 s of acceleration, nearly a whole period) the move
# leaves that mode nearly still, and identify says so.
#
#   cfstream run examples/jobs/my-crane-test-move.yaml --config examples/config-my-crane.yaml --log test-move.csv
#   cfstream identify test-move.csv
name: my-crane-test-move
steps:
  - {axis: trolley, distance: 0.5, profile: bang-coast-bang, velocity_limit: 0.24}
  - {dwell: 60.0}
