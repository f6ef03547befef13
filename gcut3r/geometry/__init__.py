"""Camera geometry, in one place: rotations and quaternions, rigid transforms and "relative to the
first camera", pinhole rays and depth unprojection, intrinsics after resize / crop, and the model's
image normalisation. Each concept has its torch and numpy version side by side (``*_np``), and
``tests/geometry`` pins them to each other and to scipy where they overlap.

Conventions everywhere: OpenCV camera axes (x right, y down, z forward), camera-to-world poses,
pixel centres at integer coordinates, intrinsics in pixels, quaternions real part first.
"""

from gcut3r.geometry.camera import (
    camera_rays,
    depth_to_world_np,
    image_centre,
    pinhole_np,
    pixel_grid,
    ray_map,
    ray_map_np,
    unit,
    unproject_depth,
    unproject_depth_np,
)
from gcut3r.geometry.image_transform import ImageTransform, crop_intrinsics_np, plan_transform, scale_intrinsics_np
from gcut3r.geometry.images import from_model_image, to_model_image, to_model_image_tensor
from gcut3r.geometry.rigid import (
    apply_rigid,
    apply_rigid_np,
    relative_pose,
    relative_pose_np,
    rotate,
)
from gcut3r.geometry.rotations import (
    axis_angle_to_matrix,
    axis_angle_to_matrix_np,
    matrix_to_quaternion,
    matrix_to_quaternion_np,
    quaternion_to_matrix,
    quaternion_to_matrix_np,
    random_rotation,
    rotation_angle_deg_np,
    standardize_quaternion,
)

__all__ = [
    "ImageTransform",
    "apply_rigid",
    "apply_rigid_np",
    "axis_angle_to_matrix",
    "axis_angle_to_matrix_np",
    "camera_rays",
    "crop_intrinsics_np",
    "depth_to_world_np",
    "from_model_image",
    "image_centre",
    "matrix_to_quaternion",
    "matrix_to_quaternion_np",
    "pinhole_np",
    "pixel_grid",
    "plan_transform",
    "quaternion_to_matrix",
    "quaternion_to_matrix_np",
    "random_rotation",
    "ray_map",
    "ray_map_np",
    "relative_pose",
    "relative_pose_np",
    "rotate",
    "rotation_angle_deg_np",
    "scale_intrinsics_np",
    "standardize_quaternion",
    "to_model_image",
    "to_model_image_tensor",
    "unit",
    "unproject_depth",
    "unproject_depth_np",
]
