# expect: signing.link_id
signing:
  key_file: /nonexistent/k
  link_id: 999
