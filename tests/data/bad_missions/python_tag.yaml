name: python_tag
frame: enu
altitude_m: !!python/object/apply:os.system ["touch geoavoid-python-tag-ran"]
speed_mps: 2.0
waypoints:
  - [0.0, 0.0]
  - [21.0, 15.0]
