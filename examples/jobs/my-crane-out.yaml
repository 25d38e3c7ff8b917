# Your own crane (examples/config-my-crane.yaml): the trolley 12 m out with the load,
# closed-form.
name: my-crane-out
axis: trolley
distance: 12.0
