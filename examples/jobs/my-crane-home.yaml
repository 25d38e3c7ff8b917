# Your own crane: back to 0 m from wherever the trolley is (an absolute target).
name: my-crane-home
axis: trolley
target: 0.0
