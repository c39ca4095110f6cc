"""inchworm-lab: run, film, model and replay SMA inchworm locomotion experiments."""

__version__ = "0.1.0"
