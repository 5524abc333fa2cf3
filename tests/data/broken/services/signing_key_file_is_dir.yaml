# expect: signing.key_file
signing:
  key_file: /tmp
