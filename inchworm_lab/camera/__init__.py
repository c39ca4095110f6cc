"""The camera side: calibration, frame sources, marker detection (files and devices at the edge;
the geometry is plain arrays)."""
