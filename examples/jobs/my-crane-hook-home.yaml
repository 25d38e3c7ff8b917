# Your own crane: the load set down, the empty hook (one mode) hoisted to 4 m, back to 0 m.
name: my-crane-hook-home
axis: trolley
target: 0.0
payload_mass: 0.0
cable_length: 4.0
