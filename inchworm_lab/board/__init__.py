"""The board side: wire protocol codec, host driver and the simulated board (docs/protocol.md)."""
