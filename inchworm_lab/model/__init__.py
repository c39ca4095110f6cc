"""The pure numerical core: shape, mechanics, gaits, surrogates and locomotion solvers.

Nothing in this package touches a serial port, a camera, a file other than the surrogate cache,
or global mutable state.
"""
