# Your own crane (examples/config-my-crane.yaml): the trolley 2 m out, closed-form.
name: my-crane-out
axis: trolley
distance: 2.0
