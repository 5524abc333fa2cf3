"""geoavoid-mav: path tracking with geometric collision avoidance for MAVLink multicopters.

Layout (each layer imports only from the ones above it):

- ``frames``      one module for every frame and unit conversion (NED wire <-> ENU paper frame,
                  geodetic <-> local).
- ``errors``      the exception hierarchy and the exit codes that go with it.
- ``guidance``    the paper's laws (Eq. 7-33), pure numpy, no I/O.
- ``path``        reference paths (lines and fillet arcs) sampled as Eq. (6).
- ``files``       mission, world and service YAML loaders with schema validation.
- ``sim``         in-process flights (kinematic model of Eq. 5) and summary scoring.
- ``mavlink``     the MAVLink layer shared by service, CLI and SITL.
- ``perception``  obstacle-distance messages into obstacles.
- ``service``     the companion-computer state machine.
- ``cli``         the ``geoavoid`` console script.
"""

__version__ = "0.1.0"
