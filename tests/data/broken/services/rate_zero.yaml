# expect: guidance_rate_hz
guidance_rate_hz: 0.0
