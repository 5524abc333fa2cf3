"""The offboard guidance service (``geoavoid serve``): the mission state machine, the guidance loop,
failsafes, the parameters of component 191, telemetry and visualisation.

Layout (docs/service.md, "The tick as a pipeline"): :mod:`.machine` is the pure transition
function; :mod:`.snapshot`, :mod:`.guide` (with :mod:`geoavoid_mav.shaping`) and
:mod:`.sender` the tick's stages, run by :mod:`.flight`; :mod:`.runner` the I/O shell that
routes a link's messages and runs the outer loop; :mod:`.config` the schema of
``configs/service.yaml``; :mod:`.params` the MAVLink parameter protocol of component 191.
"""
