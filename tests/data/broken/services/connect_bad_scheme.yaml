# expect: connect
connect: http://127.0.0.1:14540
