"""The drives as the host sees them: CANSimple frames in and out, the bus, the emulator program."""
