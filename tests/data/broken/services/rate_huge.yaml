# expect: guidance_rate_hz
guidance_rate_hz: 1.0e9
