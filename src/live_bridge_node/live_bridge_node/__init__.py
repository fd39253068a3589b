"""The live view: a Foxglove WebSocket bridge of the running graph."""
