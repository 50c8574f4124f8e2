"""Offscreen rendering of calibrated faces (the studio's own OpenGL layer), usable from any thread."""
