"""Run franka-sim (a MuJoCo-backed server that speaks the Franka network protocol) on a loopback address, offline.

This file is a standalone script for franka-sim's own virtual environment (franka-sim pins numpy 1.26 and
MuJoCo < 3.3, which cannot live next to this project's stack). It imports only the standard library, numpy,
MuJoCo and franka_sim: never this package. `lerobot_avoid_everything.real.sim_peer` starts it as a subprocess.

What it changes relative to franka-sim's own entry point, and why:
- It binds `--host` (a 127.x address) instead of 0.0.0.0, for the TCP listener *and* the UDP state socket
  (franka-sim leaves that one unbound, so the kernel would bind it to every interface on the first send).
- It never downloads: the arm model is built from the FR3 URDF that franka-sim ships, with the meshes dropped
  (they are not in the wheel) and the joint ranges replaced by `--joint-limits` (the Panda's, from this
  project's constants), so the peer refuses what the Panda would. Inertials and joint friction stay the URDF's;
  every joint gets Menagerie's rotor inertia (armature). Without collision geoms franka-sim's self-collision
  reflex is off; this project's safety layer does not rely on it.
- The arm starts at `--initial-q` (franka-sim's own start pose lines joints 1 and 3 up).
"""

import argparse
import json
import logging
import os
import signal
import socket
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

ARMATURE = 0.1  # kg·m², every joint


def offline_mjcf(joint_limits: list[list[float]], out_dir: Path) -> Path:
    """Write an MJCF of franka-sim's bundled FR3 URDF without meshes, with the given joint ranges."""
    import franka_sim
    import mujoco

    urdf = Path(franka_sim.__file__).resolve().parent / "models" / "fr3.urdf"
    root = ET.parse(urdf).getroot()
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for element in link.findall(tag):
                link.remove(element)
    arm_joints = [j for j in root.iter("joint") if j.get("type") == "revolute"]
    if len(arm_joints) != len(joint_limits):
        raise ValueError(f"--joint-limits has {len(joint_limits)} rows, the URDF has {len(arm_joints)} joints")
    for joint, (lower, upper) in zip(arm_joints, joint_limits, strict=True):
        joint.find("limit").set("lower", repr(float(lower)))
        joint.find("limit").set("upper", repr(float(upper)))
    stripped = out_dir / "fr3_no_meshes.urdf"
    stripped.write_text(ET.tostring(root, encoding="unicode"))
    spec = mujoco.MjSpec.from_file(str(stripped))
    for joint in spec.joints:
        # Rotor inertia as in MuJoCo Menagerie's Franka models: without it the light wrist (no hand here) makes
        # franka-sim's 1 kHz joint servo unstable on joint 7.
        joint.armature = ARMATURE
    spec.compile()  # MuJoCo writes XML only from a compiled spec
    mjcf = out_dir / "fr3_offline.xml"
    mjcf.write_text(spec.to_xml())
    return mjcf


def bind_udp_to(host: str) -> None:
    """Make every UDP socket franka-sim's state stream creates bind to `host` before its first send."""
    import franka_sim.server.state_stream as state_stream

    class _LoopbackSocket(socket.socket):
        def __init__(self, family=socket.AF_INET, type=socket.SOCK_STREAM, *args, **kwargs):  # noqa: A002
            super().__init__(family, type, *args, **kwargs)
            if type == socket.SOCK_DGRAM:
                self.bind((host, 0))

    class _SocketModule:
        def __getattr__(self, name):
            return getattr(socket, name)

        socket = _LoopbackSocket

    state_stream.socket = _SocketModule()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--host", default="127.0.0.1", help="loopback address to bind (clients use port 1337)")
    parser.add_argument("--joint-limits", required=True, help="JSON [[lower, upper]] * 7, rad")
    parser.add_argument("--initial-q", required=True, help="JSON list of 7 joint angles, rad")
    parser.add_argument("--ready-file", type=Path, help="written once the server accepts connections")
    args = parser.parse_args(argv)
    if not args.host.startswith("127."):
        parser.error(f"--host must be a loopback address (127.x.y.z), got {args.host!r}")
    initial_q = json.loads(args.initial_q)
    if len(initial_q) != 7:
        parser.error(f"--initial-q needs 7 values, got {len(initial_q)}")

    logging.basicConfig(level=logging.WARNING, format="[franka-sim] %(levelname)s %(message)s")
    import franka_sim.mujoco_franka_sim as mujoco_franka_sim
    import numpy as np
    from franka_sim import FrankaSimServer

    work = Path(tempfile.mkdtemp(prefix="franka_sim_"))
    mjcf = offline_mjcf(json.loads(args.joint_limits), work)
    os.environ["FR3_MJCF"] = str(mjcf)  # anything in franka-sim that resolves the model finds this one
    mujoco_franka_sim.ARM_INITIAL_Q = np.asarray(initial_q, dtype=float)
    bind_udp_to(args.host)

    sim = mujoco_franka_sim.MujocoFrankaSim(model_path=str(mjcf))
    sim.latest_joint_positions = np.asarray(initial_q, dtype=float)
    server = FrankaSimServer(host=args.host, physics_sim=sim, enable_gripper=False, protocol_version=5)

    def _stop(signum, frame):
        server.stop()
        sys.exit(0)

    signal.signal(signal.SIGTERM, _stop)
    if args.ready_file:
        # The listener is bound inside start(); report readiness from a thread that waits for it.
        import threading
        import time

        def _announce():
            while server.server_socket is None or not sim.running:
                time.sleep(0.05)
            args.ready_file.write_text(str(os.getpid()))

        threading.Thread(target=_announce, daemon=True).start()
    try:
        server.start()
    finally:
        server.stop()


if __name__ == "__main__":
    main()
