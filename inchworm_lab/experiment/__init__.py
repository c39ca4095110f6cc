"""Experiments: a run joins the board, the camera and the model in one loop, on a real rig or
the built-in simulated one, and emits its events to the session file, the view and the
per-cycle table."""
