# expect: signing.key_file
signing:
  link_id: 1
