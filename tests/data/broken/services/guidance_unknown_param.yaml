# expect: guidance.k7
guidance:
  k7: 1.0
