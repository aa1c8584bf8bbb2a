# no callbacks (callbacks=none)
