"""Pure math: closed-form on-off commands, their exact evaluation and residual vibration.

Nothing in this package performs I/O or imports another part of cfstream.
"""
