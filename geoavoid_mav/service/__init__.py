"""The offboard guidance service (``geoavoid serve``): the mission state machine, the guidance loop,
failsafes, the parameters of component 191, telemetry and visualisation.

Layout: :mod:`.machine` is the pure transition function (no sockets, no clocks of its own);
:mod:`.config` the schema of ``configs/service.yaml``; :mod:`.params` the MAVLink parameter
protocol of component 191; :mod:`.runner` the thin I/O shell that drives them over a link.
"""
