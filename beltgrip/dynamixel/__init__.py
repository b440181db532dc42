"""Dynamixel XL330-M288-T: control table, Protocol 2.0, a pty emulator, the motor bridge."""
