# expect: position_timeout_s
position_timeout_s: .nan
