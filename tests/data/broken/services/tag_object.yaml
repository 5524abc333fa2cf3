# expect: tag
connect: !!python/object/new:socket.socket []
