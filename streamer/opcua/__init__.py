"""The OPC UA gateway (``cfstream opcua``): the daemon's state and methods for PLCs and SCADA.

A process of its own that speaks to the daemon over its control socket only
(:mod:`cfstream.streamer.daemon.client`), so no OPC UA client can disturb the real-time loop.
"""
