"""franka-sim as a protocol peer for the real-robot code: start it in its own environment, wait, stop it by PID.

franka-sim (PyPI) serves the Franka network protocol backed by MuJoCo, so franky connects to it exactly as to an
arm. It pins numpy 1.26 and MuJoCo < 3.3, so it lives in its own virtual environment: `$FRANKA_SIM_PYTHON`, or
`.venv-franka-sim` next to this environment (what `scripts/setup_env.sh` builds). The server script is
`real/franka_sim_server.py` (offline model, loopback only).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from lerobot_avoid_everything.real.config_franka_panda import HOME_Q
from lerobot_avoid_everything.robot import constants as C

SERVER_SCRIPT = Path(__file__).with_name("franka_sim_server.py")


def franka_sim_python() -> Path:
    env = os.environ.get("FRANKA_SIM_PYTHON")
    path = Path(env) if env else Path(sys.prefix).parent / ".venv-franka-sim" / "bin" / "python"
    if not path.exists():
        raise FileNotFoundError(
            f"franka-sim's interpreter not found at {path}: run scripts/setup_env.sh (it builds .venv-franka-sim) "
            "or point $FRANKA_SIM_PYTHON at a Python with `franka-sim` installed"
        )
    return path


class FrankaSimPeer:
    """`with FrankaSimPeer("127.0.0.2") as peer:` a franka-sim server on that address (port 1337)."""

    def __init__(self, host: str = "127.0.0.2", initial_q=HOME_Q, start_timeout_s: float = 60.0):
        if not host.startswith("127."):
            raise ValueError(f"franka-sim must bind a loopback address (127.x.y.z), got {host!r}")
        self.host, self.initial_q, self.start_timeout_s = host, list(initial_q), start_timeout_s
        self.process: subprocess.Popen | None = None
        self.log_path: Path | None = None

    def start(self) -> FrankaSimPeer:
        work = Path(tempfile.mkdtemp(prefix="franka_sim_peer_"))
        ready, self.log_path = work / "ready", work / "server.log"
        limits = [[float(lo), float(hi)] for lo, hi in zip(C.JOINT_LIMITS_LOWER, C.JOINT_LIMITS_UPPER, strict=True)]
        cmd = [
            str(franka_sim_python()),
            str(SERVER_SCRIPT),
            "--host",
            self.host,
            "--joint-limits",
            json.dumps(limits),
            "--initial-q",
            json.dumps(self.initial_q),
            "--ready-file",
            str(ready),
        ]
        env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
        with open(self.log_path, "w") as log:
            self.process = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=work)
        deadline = time.monotonic() + self.start_timeout_s
        while not ready.exists():
            if self.process.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"franka-sim did not start on {self.host}:1337; its log:\n{self.log()}")
            time.sleep(0.05)
        return self

    def log(self) -> str:
        return self.log_path.read_text() if self.log_path and self.log_path.exists() else ""

    def stop(self) -> None:
        if self.process is None:
            return
        if self.process.poll() is None:
            os.kill(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.kill(self.process.pid, signal.SIGKILL)
                self.process.wait(timeout=10)
        self.process = None

    def __enter__(self) -> FrankaSimPeer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
