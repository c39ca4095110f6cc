"""Benchmarks that print speed and error side by side, each error against a reference or a
peer computed in the same run (`inchworm-lab bench model|track`)."""
