"""MAVLink plumbing shared by the service, the CLI and the bundled SITL.

- ``modes``     PX4 and ArduPilot Copter mode tables and custom_mode packing (the one place).
- ``messages``  shared message helpers: encoder, type masks, OBSTACLE_DISTANCE encode/decode,
                time stamps from the simulation clock.
"""
