start: {x: 0.0, y: 0.0, yaw_deg: 35.54}
obstacles: []
