"""Hardware drivers: the servo amplifier and encoder on CAN, through python-can."""
