"""Live 3D viewer in the browser (viser): ``robofish view``.  See docs/viewer.md."""
