# The paper's crane move: 4 m with the closed-form two-mode command at the velocity limit.
name: trolley-4m
axis: trolley
distance: 4.0
profile: closed-form
velocity_limit: 0.339
