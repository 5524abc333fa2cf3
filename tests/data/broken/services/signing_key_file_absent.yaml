# expect: signing.key_file
signing:
  key_file: /nonexistent/geoavoid/signing.key
