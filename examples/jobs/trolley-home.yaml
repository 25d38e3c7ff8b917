# Back to the trolley's home position, wherever it is: an absolute target.
name: trolley-home
axis: trolley
target: 0.0
