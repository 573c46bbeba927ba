"""The simulated rig: plants with friction, and a device that answers on the CAN bus."""
