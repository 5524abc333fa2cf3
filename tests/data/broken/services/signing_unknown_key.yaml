# expect: signing.secret
signing:
  key_file: /nonexistent/k
  secret: 00112233
