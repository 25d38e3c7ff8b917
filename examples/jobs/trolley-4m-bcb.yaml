# The same 4 m move as a bang-coast-bang command: the baseline that leaves the hook swinging.
name: trolley-4m-bcb
axis: trolley
distance: 4.0
profile: bang-coast-bang
velocity_limit: 0.339
