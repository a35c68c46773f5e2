raise RuntimeError('model weights missing')
