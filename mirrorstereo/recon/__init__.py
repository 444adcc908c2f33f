"""Reconstruction: disparity -> depth (calibrated pinhole or the paper's mirror formula) -> coloured point
cloud, per-object measurements, and :func:`reconstruct_frame`, the whole chain for one raw frame."""

from mirrorstereo.recon.cloud import (
    DEPTH_MODELS,
    NEAR_MM,
    DepthModel,
    PointCloud,
    default_depth_model,
    depth_from_disparity,
    max_disparity_px,
    mirror_focal_mm,
    pixel_rays,
    point_cloud,
    points_from_depth,
    points_from_pinhole,
    sensor_pitch_mm,
)
from mirrorstereo.recon.cylinders import Cylinder, CylinderConfig, cylinder_depth, object_cylinder
from mirrorstereo.recon.faces import FacesConfig, faces_surface
from mirrorstereo.recon.measure import (MeasureConfig, ObjectMeasurement, ObjectReconstruction, measure_objects,
                                        planar_wall_depth, reconstruct_objects, triangle_areas)
from mirrorstereo.recon.pipeline import Reconstruction, reconstruct_frame
from mirrorstereo.recon.surface import SurfaceConfig, object_surface

__all__ = [
    "Cylinder",
    "CylinderConfig",
    "DEPTH_MODELS",
    "DepthModel",
    "FacesConfig",
    "MeasureConfig",
    "NEAR_MM",
    "ObjectMeasurement",
    "ObjectReconstruction",
    "PointCloud",
    "Reconstruction",
    "SurfaceConfig",
    "cylinder_depth",
    "default_depth_model",
    "depth_from_disparity",
    "faces_surface",
    "max_disparity_px",
    "measure_objects",
    "mirror_focal_mm",
    "object_cylinder",
    "object_surface",
    "pixel_rays",
    "planar_wall_depth",
    "point_cloud",
    "points_from_depth",
    "points_from_pinhole",
    "reconstruct_frame",
    "reconstruct_objects",
    "sensor_pitch_mm",
    "triangle_areas",
]
