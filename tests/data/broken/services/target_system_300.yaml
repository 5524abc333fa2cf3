# expect: target_system
target_system: 300
