# A diagonal move: trolley 3 m and bridge -2 m at once, both closed-form, on the same tick.
name: diagonal
moves:
  - {axis: trolley, distance: 3.0}
  - {axis: bridge, distance: -2.0, velocity_limit: 0.2}
