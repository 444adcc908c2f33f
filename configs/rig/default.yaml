# Default rig: convex mirrors of large radius (R = 1000 mm, F = 500 mm).
# Camera looks along +z (x right, y down, mm). The two caps meet at x = 0, 150 mm ahead of the camera;
# each is pitched 40 deg so that its view goes up and back over the camera (no self-occlusion) and yawed
# 14.5 deg toward the other so that the two views overlap across the working range.
name: default
camera:
  resolution: [640, 480]          # (w, h) px
  focal_mm: 4.0                   # lens focal length (lambda)
  pixel_size_mm: [0.006, 0.006]   # (sx, sy): fx = fy = 666.7 px
  principal_point_px: [321.5, 241.0]
  distortion: [-0.02, 0.005, 0.0] # k1 k2 k3, OpenCV convention
mirrors:
  - name: left                    # on the camera's -x side: the left half of the raw frame
    vertex_mm: [-36.0, 0.0, 140.69]
    normal: [0.191802, -0.642788, -0.741644]
    radius_mm: 1000.0
    aperture_mm: 240.0
  - name: right
    vertex_mm: [36.0, 0.0, 140.69]
    normal: [-0.191802, -0.642788, -0.741644]
    radius_mm: 1000.0
    aperture_mm: 240.0
edge_distance_mm: 150.0             # k: camera centre to the mirrors' common edge
working_range_mm: [300.0, 800.0]  # distances from the edge where scenes are placed
