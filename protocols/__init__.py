"""Wire formats as pure code (bytes in, values out, no I/O), and the error types every part shares.

This package imports nothing else of forcepool, so every other part may import it.
"""
