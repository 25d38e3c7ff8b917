# The trolley 4 m out, two seconds at rest, and back home to 0 m: one job of steps, so the
# home move starts from where the out move left the trolley (and its load calm).
name: trolley-there-and-back
steps:
  - {axis: trolley, distance: 4.0}
  - {dwell: 2.0}
  - {axis: trolley, target: 0.0}
