"""Ground-station operations: what an operator's tool does to a vehicle over MAVLink.

- ``link``      who the ground station is on the link (:class:`LinkIdentity`), its signing, and
                opening the ground link;
- ``control``   the service's commands, MISSION_START and abort (pause), acknowledged;
- ``transfer``  a mission file's upload (validated, read back, its GA_* values set) and the
                vehicle's mission downloaded as a mission file.

The CLI (``geoavoid mission upload|download|start|abort``) wraps these in argparse; the
full-stack simulation (``geoavoid sim --model full``) and the benches fly through them, so a
simulated flight is uploaded and started exactly as an operator's is. Nothing here parses
command lines or prints.
"""
