"""feeding-viz: a live Foxglove view of the stack (WebSocket on localhost), and the typed 3D channels."""
