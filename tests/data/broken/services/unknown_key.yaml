# expect: guidance_rate
guidance_rate: 50.0
