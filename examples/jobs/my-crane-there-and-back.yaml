# Your own crane (examples/config-my-crane.yaml): the trolley 2 m out, a second at rest, and
# home to 0 m, as one job of steps (the home move starts where the out move left the trolley).
name: my-crane-there-and-back
steps:
  - {axis: trolley, distance: 2.0}
  - {dwell: 1.0}
  - {axis: trolley, target: 0.0}
