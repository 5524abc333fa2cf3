"""The SITL's MAVLink autopilot emulation: endpoints, routing, personalities, commands, setpoints.

``handlers`` fixes the interface to the protocol servers (mission, parameters, MAVFTP);
``core`` runs the vehicle behind a PX4 or ArduPilot personality (``personality``).
"""
