"""The rig's CAN protocol: config/testbed.dbc compiled into pure codecs, its CRC, the bus load it
puts on the wire, and opening a python-can bus from the config. The driver and the simulated
rig both speak through it, so the two ends of the bus cannot drift apart."""
