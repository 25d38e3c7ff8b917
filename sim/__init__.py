"""Plant models, exact simulation and evaluation metrics: how a command is known to work
before it moves steel, and how the in-process plant behaves.

Imports profiles only (never drivers or streamer).
"""
