"""Offline studies, one library call each, returning a result dataclass: the shape at one
actuation, a simulated gait, the sensitivity grid, markers on stills, a rendered scene, a
tracked video. The CLI's commands are thin wrappers around these."""
