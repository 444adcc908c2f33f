"""Seeded random object scenes: 1-4 spheres, boxes and cylinders in front of a textured wall.

The scenes feed the segmentation and reconstruction acceptance tests: every object lies in the working
volume (its centre 300-800 mm from the mirrors, in the rig's scene frame), is seen whole by both mirror
views (paraxial check, with a margin), does not touch another object, stands clear of the wall and, unless
``allow_occlusion``, hides no part of another object in either view (checked on bounding balls from the
paraxial virtual centres, so it is conservative).

Example:
    >>> scene = random_object_scene(3)
    >>> scene == random_object_scene(3), scene.objects[0].kind, scene.objects[0].background
    (True, 'plane', True)
    >>> 1 <= len(scene.objects) - 1 <= 4
    True
"""

from __future__ import annotations

import math

import numpy as np

from mirrorstereo.check import MirrorStereoError
from mirrorstereo.rig.spec import RigSpec
from mirrorstereo.rig.virtual import virtual_cameras
from mirrorstereo.sim.board import _corners_in_views
from mirrorstereo.sim.raytrace import scene_frame
from mirrorstereo.sim.scene import PrimitiveSpec, SceneSpec
from mirrorstereo.sim.textures import TextureSpec

KINDS = ("sphere", "box", "cylinder")


def _default_rig() -> RigSpec:
    from mirrorstereo.config import resolve_config
    from mirrorstereo.rig.spec import load_rig

    return load_rig(resolve_config("default", "rig"))


def _random_object(rng: np.random.Generator, kind: str, centre: np.ndarray, seed: int) -> tuple[PrimitiveSpec, float]:
    """One primitive and the radius of a ball that holds it, mm."""
    rotation = tuple(float(a) for a in rng.uniform(-40.0, 40.0, 3))
    texture = TextureSpec(kind="noise", colour=tuple(float(c) for c in rng.uniform(0.2, 0.9, 3)),
                          scale_mm=float(rng.uniform(5.0, 9.0)), seed=seed)
    centre_t = tuple(float(v) for v in centre)
    if kind == "sphere":
        radius = float(rng.uniform(30.0, 60.0))
        return PrimitiveSpec("sphere", centre_t, radius_mm=radius, texture=texture), radius
    if kind == "box":
        size = tuple(float(s) for s in rng.uniform(45.0, 95.0, 3))
        return (PrimitiveSpec("box", centre_t, rotation, size_mm=size, texture=texture),
                float(np.linalg.norm(size)) / 2)
    radius, height = float(rng.uniform(22.0, 45.0)), float(rng.uniform(50.0, 110.0))
    return (PrimitiveSpec("cylinder", centre_t, rotation, radius_mm=radius, height_mm=height, texture=texture),
            math.hypot(radius, height / 2))


def _apart_in_views(centres: np.ndarray, radii: np.ndarray, eyes: list[np.ndarray], gap_rad: float) -> bool:
    """True if, seen from every eye (3,), the balls (centres (N, 3), radii (N,), world mm) keep an angular
    gap of at least ``gap_rad`` between their outlines: no object hides another in any view."""
    for eye in eyes:
        rays = centres - eye
        distance = np.linalg.norm(rays, axis=1)
        half = np.arcsin(np.clip(radii / distance, 0.0, 1.0))
        cosines = np.clip((rays / distance[:, None]) @ (rays / distance[:, None]).T, -1.0, 1.0)
        apart = np.arccos(cosines) >= half[:, None] + half[None, :] + gap_rad
        if not np.all(apart | np.eye(len(radii), dtype=bool)):
            return False
    return True


class PlacementError(MirrorStereoError, ValueError):
    """No placement of a seed's objects was found in the rig's views (a few seeds of narrow requests)."""


def random_object_scene(seed: int, rig: RigSpec | None = None, count: int | None = None,
                        depth_range_mm: tuple[float, float] = (300.0, 800.0), wall_mm: float = 950.0,
                        margin_px: float = 16.0, allow_occlusion: bool = False,
                        kinds: tuple[str, ...] | None = None) -> SceneSpec:
    """A seeded scene: a textured wall (background) and ``count`` objects (1-4 at random if None).

    Args:
        seed: seeds everything (kinds, sizes, poses, colours, textures).
        rig: the rig whose views must see each object; None: the shipped default rig.
        count: number of objects, 1..4; None draws it (or takes ``len(kinds)``).
        depth_range_mm: (near, far) range of object centres, distance from the mirrors, mm.
        wall_mm: distance of the wall from the mirrors, mm; every object ends at least 40 mm before it.
        margin_px: the objects' bounding balls stay this far inside both paraxial views, px.
        allow_occlusion: False: no object hides part of another in either view (each is seen whole, so
            its visible area and volume are well defined); True: objects need only not touch.
        kinds: the objects' kinds in order (``sphere``, ``box``, ``cylinder``); None draws each.

    Returns:
        SceneSpec whose first primitive is the wall (object id 0), then the objects (ids 1..count).

    Raises:
        ValueError: a bad ``count`` or ``kinds``.
        PlacementError: no placement found for this seed (rig views too narrow for the requested objects;
            with the three kinds and no occlusion about one seed in 400 on the default rig, e.g. 1165).
    """
    rig = _default_rig() if rig is None else rig
    rng = np.random.default_rng(seed)
    drawn = int(rng.integers(1, 5))
    count = (drawn if kinds is None else len(kinds)) if count is None else int(count)
    if not 1 <= count <= 4:
        raise ValueError(f"count: expected 1..4 objects, got {count}")
    if kinds is not None and (len(kinds) != count or any(k not in KINDS for k in kinds)):
        raise ValueError(f"kinds: expected {count} of {KINDS}, got {kinds}")
    origin, frame_R = scene_frame(rig)
    near, far = depth_range_mm
    wall_texture = TextureSpec(kind="noise", colour=tuple(float(c) for c in rng.uniform(0.45, 0.85, 3)),
                               scale_mm=float(rng.uniform(10.0, 16.0)), seed=seed * 10 + 1)
    wall = PrimitiveSpec("plane", (0.0, 0.0, wall_mm), texture=wall_texture, background=True)
    eyes = [camera.centre_mm for camera in virtual_cameras(rig)]
    placed: list[tuple[np.ndarray, float]] = []
    objects: list[PrimitiveSpec] = []
    for _ in range(400 * count):
        kind = KINDS[int(rng.integers(len(KINDS)))]
        kind = kind if kinds is None else kinds[len(objects)]
        z = float(rng.uniform(near, far))
        spread = 0.3 * (z + 150.0)  # about the views' shared field (as the calibration boards use)
        centre = np.array([rng.uniform(-spread, spread), rng.uniform(-spread, spread), z])
        spec, radius = _random_object(rng, kind, centre, seed * 10 + 2 + len(objects))
        if centre[2] + radius > wall_mm - 40.0:
            continue
        if any(np.linalg.norm(centre - c) < radius + r + 15.0 for c, r in placed):
            continue
        # the ball's silhouette extremes (scene x, y) plus its nearest point must sit inside both views
        offsets = np.array([[radius, 0, 0], [-radius, 0, 0], [0, radius, 0], [0, -radius, 0], [0, 0, -radius]])
        world = origin + (centre + offsets) @ frame_R.T
        if not _corners_in_views(rig, world, margin_px):
            continue
        if not allow_occlusion and placed:
            centres = origin + np.array([c for c, _ in placed] + [centre]) @ frame_R.T
            radii = np.array([r for _, r in placed] + [radius])
            if not _apart_in_views(centres, radii, eyes, gap_rad=0.01):
                continue
        placed.append((centre, radius))
        objects.append(spec)
        if len(objects) == count:
            light = tuple(float(v) for v in (rng.uniform(-0.5, 0.5), rng.uniform(-0.7, -0.2), -1.0))
            return SceneSpec(name=f"random-{seed}", objects=(wall, *objects), light_direction=light,
                             ambient=float(rng.uniform(0.3, 0.45)))
    raise PlacementError(f"rig {rig.name!r}, seed {seed}: placed only {len(objects)} of {count} objects that "
                         f"both views see")
