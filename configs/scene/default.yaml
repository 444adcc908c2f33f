# The shipped demo scene: three objects of known size in front of a textured wall, in the rig's scene
# frame (z: distance from the mirrors, x right and y down as seen in the stereo-left view; mm, degrees).
name: default
light_direction: [0.4, -0.5, -1.0]
ambient: 0.35
objects:
  - kind: plane            # back wall, 850 mm away
    centre_mm: [0.0, 0.0, 850.0]
    background: true
    texture: {kind: noise, colour: [0.75, 0.7, 0.6], scale_mm: 14.0, seed: 1}
  - kind: sphere
    centre_mm: [-90.0, -20.0, 520.0]
    radius_mm: 55.0
    texture: {kind: noise, colour: [0.85, 0.35, 0.25], scale_mm: 7.0, seed: 2}
  - kind: box
    centre_mm: [60.0, 40.0, 620.0]
    size_mm: [90.0, 90.0, 90.0]
    rotation_deg: [15.0, 30.0, 0.0]
    texture: {kind: noise, colour: [0.3, 0.6, 0.85], scale_mm: 8.0, seed: 3}
  - kind: cylinder
    centre_mm: [20.0, -70.0, 420.0]
    radius_mm: 30.0
    height_mm: 80.0
    rotation_deg: [90.0, 0.0, 0.0]
    texture: {kind: stripes, colour: [0.4, 0.8, 0.4], scale_mm: 6.0}
