"""Small helpers shared by the tests: real MAVLink bytes between in-process peers, free UDP
ports, and a launcher for the ``geoavoid sitl`` subprocess."""
