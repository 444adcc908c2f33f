"""Checkerboard frames for calibration: seeded random board poses in the working volume that both
mirror views see whole, rendered with anti-aliasing, with the true corner positions.

Example:
    >>> from mirrorstereo.rig.spec import load_rig
    >>> rig = load_rig("configs/rig/planar.yaml")
    >>> poses = random_board_poses(rig, BoardSpec(), count=3, seed=0)
    >>> len(poses), poses[0].kind
    (3, 'board')
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mirrorstereo.check import ValueRangeError
from mirrorstereo.rig.optics import project_points
from mirrorstereo.rig.spec import RigSpec
from mirrorstereo.rig.virtual import virtual_cameras
from mirrorstereo.sim.raytrace import scene_frame
from mirrorstereo.sim.render import Frame, RenderOptions, render
from mirrorstereo.sim.scene import PrimitiveSpec, SceneSpec, board_corners_local, rotation_from_euler_deg


@dataclass(frozen=True)
class BoardSpec:
    """A calibration board: inner corners (cols, rows) and square size, mm.

    The square diagonally outside the first corner is black (see ``render._board_albedo``).
    """

    corners: tuple[int, int] = (9, 6)
    square_mm: float = 16.0

    def __post_init__(self) -> None:
        if min(self.corners) < 3 or not self.square_mm > 0:
            raise ValueError(f"board: expected at least 3x3 corners and a positive square, got "
                             f"{self.corners}, {self.square_mm}")
        if sum(self.corners) % 2 == 0:
            # With cols + rows odd the squares diagonal to the first and last corners differ in colour,
            # which tells a board's origin from its 180-degree rotation.
            raise ValueError(f"board: cols + rows must be odd (e.g. 9x6), got {self.corners}")


def _corners_in_views(rig: RigSpec, world_corners: np.ndarray, margin_px: float) -> bool:
    """True if every corner projects inside its own half of both (paraxial) views, with a margin."""
    w, h = rig.camera.resolution
    split_view = w - 1 - rig.camera.principal_point_px[0]  # the mirrors' edge, in flipped coordinates
    for index, cam in enumerate(virtual_cameras(rig)):
        local = (world_corners - cam.centre_mm) @ cam.R.T
        if np.any(local[:, 2] <= 0):
            return False
        uv = project_points(local, cam.K, cam.distortion)
        # mirror 0 (raw left half) shows up on the right of its flipped view
        lo, hi = (split_view + margin_px, w - 1 - margin_px) if index == 0 else (margin_px, split_view - margin_px)
        if not (np.all((uv[:, 0] > lo) & (uv[:, 0] < hi)) and np.all((uv[:, 1] > margin_px) & (uv[:, 1] < h - 1 - margin_px))):
            return False
    return True


def random_board_poses(rig: RigSpec, board: BoardSpec, count: int, seed: int,
                       margin_px: float = 12.0, max_tilt_deg: float = 35.0,
                       depth_range_mm: tuple[float, float] | None = None) -> list[PrimitiveSpec]:
    """``count`` seeded board primitives (scene frame) whose corners both views see.

    Depths are stratified over the working range so that the boards span the whole working depth.
    """
    near, far = depth_range_mm or rig.working_range_mm
    rng = np.random.default_rng(seed)
    origin, frame_R = scene_frame(rig)
    cols, rows = board.corners
    half = np.array([(cols - 1) * board.square_mm / 2, (rows - 1) * board.square_mm / 2, 0.0])
    template = PrimitiveSpec("board", (0.0, 0.0, 0.0), board_corners=board.corners, square_mm=board.square_mm)
    corners = board_corners_local(template)
    poses: list[PrimitiveSpec] = []
    for attempt in range(count * 400):
        stratum = len(poses) % count
        z = near + (far - near) * (stratum + rng.random()) / count
        spread = 0.28 * (z + 150.0)  # stay near the views' shared field
        centre = np.array([rng.uniform(-spread, spread), rng.uniform(-spread, spread), z])
        angles = (rng.uniform(-max_tilt_deg, max_tilt_deg), rng.uniform(-max_tilt_deg, max_tilt_deg),
                  rng.uniform(-20.0, 20.0))
        R = rotation_from_euler_deg(angles)
        board_origin = centre - R @ half
        world = origin + (board_origin + corners @ R.T) @ frame_R.T
        if _corners_in_views(rig, world, margin_px):
            poses.append(PrimitiveSpec("board", tuple(float(v) for v in board_origin), tuple(angles),
                                       board_corners=board.corners, square_mm=board.square_mm))
            if len(poses) == count:
                return poses
    raise ValueRangeError(f"rig {rig.name!r}: found only {len(poses)} of {count} board poses that both views see; "
                     f"use a smaller board or a wider working range")


def board_scene(pose: PrimitiveSpec, name: str = "board") -> SceneSpec:
    """A scene with one board in front of a plain dark background, lit from the viewer's side."""
    return SceneSpec(name=name, objects=(pose,), light_direction=(0.0, 0.0, -1.0), ambient=0.6,
                     background_colour=(0.3, 0.3, 0.3))


def board_world_corners(rig: RigSpec, pose: PrimitiveSpec) -> np.ndarray:
    """(cols * rows, 3) true corner positions of a board pose, world mm, OpenCV order."""
    origin, frame_R = scene_frame(rig)
    R = rotation_from_euler_deg(pose.rotation_deg)
    local = board_corners_local(pose) @ R.T + np.asarray(pose.centre_mm)
    return origin + local @ frame_R.T


def render_boards(rig: RigSpec, board: BoardSpec, count: int, seed: int,
                  options: RenderOptions = RenderOptions(supersample=4, noise_sigma=1.0),
                  depth_range_mm: tuple[float, float] | None = None) -> list[tuple[Frame, np.ndarray]]:
    """Render ``count`` board frames; returns (frame, true world corners (N, 3) mm) pairs.

    ``depth_range_mm``: (near, far) board distances from the mirrors' edge, mm; None: the rig's working
    range (:func:`random_board_poses`)."""
    from tqdm import tqdm

    out = []
    poses = random_board_poses(rig, board, count, seed, depth_range_mm=depth_range_mm)
    for i, pose in enumerate(tqdm(poses, desc=f"rendering boards ({rig.name})", unit="frame", leave=False)):
        opts = RenderOptions(supersample=options.supersample, noise_sigma=options.noise_sigma,
                             blur_sigma_px=options.blur_sigma_px, vignetting=options.vignetting,
                             gain=options.gain, seed=seed * 1000 + i)
        out.append((render(rig, board_scene(pose), opts), board_world_corners(rig, pose)))
    return out
