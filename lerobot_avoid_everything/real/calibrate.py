"""Eye-to-hand calibration of a depth camera from marker observations, written as a `calibration_file`.

    python -m lerobot_avoid_everything.real.calibrate observations.json --camera front \
        --intrinsics 615.0 615.0 320.0 240.0 --depth-scale 0.001 --out cams.json

`observations.json` is a list of `{"q": [7 joint angles, rad], "camera_xyz": [x, y, z]}`: for each of ≥ 3
(better ≥ 8, spread over the workspace) arm poses, the joint angles and where the camera saw a marker fixed at
the gripper's `right_gripper` frame origin (its optical frame, metres; e.g. a sphere's centre fitted in the
depth cloud). The gripper position comes from forward kinematics; the rigid fit (`cloud.fit_rigid_transform`)
gives `T_base_camera`, and the RMS residual says how well it fits. An existing `--out` file keeps its other
cameras.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def calibrate(observations: list[dict]) -> tuple[np.ndarray, float]:
    """`(T_base_camera, rms_m)` from `[{"q": (7,), "camera_xyz": (3,)}, ...]`."""
    import torch

    from lerobot_avoid_everything.real.cloud import fit_rigid_transform
    from lerobot_avoid_everything.robot.kinematics import frame_pose

    for i, o in enumerate(observations):
        if set(o) < {"q", "camera_xyz"} or len(o["q"]) != 7 or len(o["camera_xyz"]) != 3:
            raise ValueError(f"observation {i} must have 'q' (7 numbers) and 'camera_xyz' (3 numbers), got {o}")
    q = torch.as_tensor([o["q"] for o in observations], dtype=torch.float64)
    gripper_base = frame_pose(q)[:, :3, 3].numpy()
    return fit_rigid_transform(np.array([o["camera_xyz"] for o in observations]), gripper_base)


def main(argv: list[str] | None = None) -> None:
    from lerobot_avoid_everything._cli import ArgumentParser
    from lerobot_avoid_everything.real.cloud import CameraCalibration, load_calibrations, save_calibrations

    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("observations", type=Path, help="JSON list of {q, camera_xyz}")
    ap.add_argument("--camera", required=True, help="camera name, as in --robot.cameras")
    ap.add_argument("--intrinsics", type=float, nargs=4, required=True, metavar=("FX", "FY", "CX", "CY"))
    ap.add_argument("--depth-scale", type=float, default=0.001, help="metres per depth unit (RealSense: 0.001)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    if not args.observations.is_file():
        ap.error(f"observations {args.observations} is not a file")
    fx, fy, cx, cy = args.intrinsics
    if not (fx > 0 and fy > 0 and cx >= 0 and cy >= 0):
        ap.error(f"--intrinsics needs FX, FY > 0 and CX, CY >= 0 (pixels), got {args.intrinsics}")
    if not 0 < args.depth_scale < 1:
        ap.error(f"--depth-scale must be in (0, 1) metres per unit, got {args.depth_scale}")
    try:
        observations = json.loads(args.observations.read_text())
    except ValueError as exc:
        ap.error(f"observations {args.observations} is not JSON: {exc}")
    T, rms = calibrate(observations)
    calibrations = load_calibrations(args.out) if args.out.exists() else {}
    calibrations[args.camera] = CameraCalibration(
        fx=fx, fy=fy, cx=cx, cy=cy, T_base_camera=T.tolist(), depth_scale=args.depth_scale
    )
    save_calibrations(args.out, calibrations)
    print(f"{args.camera}: RMS residual {rms * 1000:.1f} mm over the observations; written to {args.out}")  # noqa: T201


if __name__ == "__main__":
    main()
