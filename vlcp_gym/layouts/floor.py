"""The LIBERO-Object floor scene: props scattered on the floor, the basket in front."""

from __future__ import annotations

from vlcp_gym.scene import SceneLayout, SurfaceRegion

R = SurfaceRegion

FLOOR = SceneLayout(
    name="FLOOR",
    surface="floor",
    surface_rgba=(0.5, 0.38, 0.27, 1.0),
    regions={
        "floor_target_object_region": R((0.02, 0.06), (0.05, 0.04)),
        "floor_other_object_region_0": R((0.19, 0.21), (0.03, 0.03)),
        "floor_other_object_region_1": R((-0.1, 0.25), (0.03, 0.03)),
        "floor_other_object_region_2": R((0.21, 0.02), (0.03, 0.03)),
        "floor_other_object_region_3": R((0.26, -0.2), (0.03, 0.03)),
        "floor_other_object_region_4": R((-0.16, 0.04), (0.03, 0.03)),
        "floor_bin_region": R((-0.01, -0.23), (0.03, 0.02), yaw_range=(-0.3, 0.3)),
    },
)
