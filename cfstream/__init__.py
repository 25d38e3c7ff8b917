"""cfstream: closed-form on-off commands for flexible systems, streamed as velocity setpoints."""

__version__ = "0.2.0"
