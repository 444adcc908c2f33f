"""mirrorstereo: 3D reconstruction with a single camera and two convex mirrors."""

__version__ = "0.1.0"
