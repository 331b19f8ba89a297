"""The simulator as a separate process that acts as SONIC's deploy: ZMQ in, g1_debug and camera out.

Sockets (the deploy's layout, so the real-robot path can be tested against it):
- SUB connects to tcp://localhost:5556 (``--zmq-host/--zmq-port``) and reads the ``planner``
  and ``command`` topics our bridge binds and publishes (SONIC's ``zmq_manager`` input);
- PUB binds tcp://*:5557 and publishes the ``g1_debug`` msgpack state every control tick
  (pipeline.sonic.state.StatePublisher);
- PUB binds tcp://*:5558 and publishes head-camera frames, topic ``head_rgbd``: one
  multipart message [topic, msgpack header, rgb bytes (h, w, 3) u8, depth bytes (h, w) f32 m].
  The header holds t_s, width, height, fx, fy, cx, cy and T_world_camera (16 floats, row
  major, OpenCV optical frame). Rendering needs an OpenGL backend (MUJOCO_GL=egl); with
  ``--no-camera`` the socket is not opened.
The ball machine launches a ball every ``--launch-period`` seconds (0 disables).
The executor is SONIC-faithful by default (``--executor ideal``: the planner's own model, an upper bound).
Run: ``python -m sim.executor_process --preset standard``; stop with Ctrl-C.
"""
from __future__ import annotations

import argparse
import logging
import time

import msgpack
import numpy as np
import zmq

from pipeline.sonic.protocol import COMMAND_TOPIC, PLANNER_TOPIC, ProtocolError, decode_command
from pipeline.sonic.state import StatePublisher
from sim.ball_machine import BallMachine
from sim.executor_params import DEFAULT_EXECUTOR, EXECUTOR_KINDS, make_executor
from sim.scene import SceneConfig
from sim.world import SimWorld

log = logging.getLogger(__name__)

CAMERA_TOPIC = b"head_rgbd"


class ExecutorProcess:
    """Owns the SimWorld, the executor and the sockets; ``run`` paces the loop to real time."""

    def __init__(self, *, zmq_host: str = "localhost", zmq_port: int = 5556, state_port: int = 5557,
                 camera_port: int | None = 5558, control_rate_hz: float = 50.0, camera_rate_hz: float = 30.0,
                 preset: str = "standard", seed: int = 0, launch_period_s: float = 4.0, g1_mjcf: str | None = None,
                 executor: str = DEFAULT_EXECUTOR, executor_params: str | None = None) -> None:  # fmt: skip
        self.world = SimWorld(SceneConfig(g1_mjcf=g1_mjcf))
        self.executor = make_executor(executor, self.world, executor_params)
        self._ctx = zmq.Context()
        self._sub = self._ctx.socket(zmq.SUB)
        self._sub.setsockopt(zmq.LINGER, 0)
        for topic in (PLANNER_TOPIC, COMMAND_TOPIC):
            self._sub.setsockopt(zmq.SUBSCRIBE, topic)
        self._sub.connect(f"tcp://{zmq_host}:{zmq_port}")
        self.state_pub = StatePublisher(f"tcp://*:{state_port}", context=self._ctx)
        self._camera_pub = None
        self._camera = None
        self._renderer = None  # made by the loop's thread: GL contexts are bound to the thread that made them
        if camera_port is not None:
            import mujoco

            self._camera_pub = self._ctx.socket(zmq.PUB)
            self._camera_pub.setsockopt(zmq.SNDHWM, 2)
            self._camera_pub.bind(f"tcp://*:{camera_port}")
            self._camera = mujoco.MjvOption()
            self._camera.geomgroup[2] = 0  # hide robot meshes and collision geoms, as the head camera does
            self._camera.geomgroup[3] = 0
        self.control_dt = 1.0 / control_rate_hz
        self.camera_dt = 1.0 / camera_rate_hz
        self.machine = BallMachine(preset, seed) if launch_period_s > 0 else None
        self.launch_period_s = launch_period_s
        self.planner_received = 0
        self.bad_messages = 0

    def poll_commands(self) -> None:
        """Drain the SUB socket: planner messages go to the executor (behind its latency)."""
        while True:
            try:
                data = self._sub.recv(zmq.NOBLOCK)
            except zmq.Again:
                return
            try:
                if data.startswith(PLANNER_TOPIC):
                    self.executor.receive(data, self.world.t_s)
                    self.planner_received += 1
                elif data.startswith(COMMAND_TOPIC):
                    cmd = decode_command(data)
                    log.info("command: start=%s stop=%s planner=%s", cmd.start, cmd.stop, cmd.planner)
            except ProtocolError as exc:
                self.bad_messages += 1
                log.warning("dropped bad message (%d so far): %s", self.bad_messages, exc)

    def publish_camera(self) -> None:
        if self._camera_pub is None:
            return
        import mujoco

        from sim.rgbd_camera import intrinsics_from_fovy

        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.world.model, height=240, width=424)
        r = self._renderer
        cam = self.world.camera_id
        r.update_scene(self.world.data, camera=cam, scene_option=self._camera)
        rgb = r.render()
        r.enable_depth_rendering()
        r.update_scene(self.world.data, camera=cam, scene_option=self._camera)
        depth = r.render().astype(np.float32)
        r.disable_depth_rendering()
        intr = intrinsics_from_fovy(float(self.world.model.cam_fovy[cam]), rgb.shape[1], rgb.shape[0])
        header = {"t_s": self.world.t_s, "width": rgb.shape[1], "height": rgb.shape[0], "fx": intr.fx, "fy": intr.fy,
                  "cx": intr.cx, "cy": intr.cy, "T_world_camera": self.world.head_camera_pose().reshape(-1).tolist()}  # fmt: skip
        self._camera_pub.send_multipart([CAMERA_TOPIC, msgpack.packb(header), rgb.tobytes(), depth.tobytes()], copy=False)

    def run(self, duration_s: float | None = None) -> None:
        """Real-time loop: poll, step physics one control tick, publish state; camera and launches on their clocks."""
        steps = max(1, int(round(self.control_dt / self.world.timestep_s)))
        next_camera = next_launch = 0.0
        wall0 = time.perf_counter()
        try:
            self._loop(duration_s, steps, next_camera, next_launch, wall0)
        finally:
            if self._renderer is not None:  # released by the thread that made its GL context
                self._renderer.close()
                self._renderer = None

    def _loop(self, duration_s: float | None, steps: int, next_camera: float, next_launch: float, wall0: float) -> None:
        while duration_s is None or self.world.t_s < duration_s:
            self.poll_commands()
            if self.machine is not None and self.world.t_s >= next_launch:
                launch = self.machine.sample()
                self.world.launch_ball(launch)
                next_launch += self.launch_period_s
            self.world.step(steps, pre_step=self.executor.pre_step)
            self.state_pub.publish(self.executor.g1_debug_state())
            if self.world.t_s >= next_camera:
                self.publish_camera()
                next_camera += self.camera_dt
            lag = self.world.t_s - (time.perf_counter() - wall0)
            if lag > 0:
                time.sleep(lag)

    def close(self) -> None:
        self.state_pub.close()
        if self._camera_pub is not None:
            self._camera_pub.close(0)
        self._sub.close(0)
        self._ctx.term()


def main() -> None:
    parser = argparse.ArgumentParser(description="MuJoCo G1 that stands in for SONIC's deploy over ZMQ")
    parser.add_argument("--zmq-host", default="localhost")
    parser.add_argument("--zmq-port", type=int, default=5556)
    parser.add_argument("--state-port", type=int, default=5557)
    parser.add_argument("--camera-port", type=int, default=5558)
    parser.add_argument("--no-camera", action="store_true")
    parser.add_argument("--preset", default="standard")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--launch-period", type=float, default=4.0, help="seconds between balls (0: none)")
    parser.add_argument("--duration", type=float, default=None, help="stop after this much sim time [s]")
    parser.add_argument("--g1-model", default=None)
    parser.add_argument("--executor", default=DEFAULT_EXECUTOR, choices=EXECUTOR_KINDS,
                        help="sonic (SONIC-faithful, default) or ideal (the planner's own model, an upper bound)")
    parser.add_argument("--executor-params", default=None, help="sonic executor parameter file (calibrate-executor)")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    proc = ExecutorProcess(zmq_host=args.zmq_host, zmq_port=args.zmq_port, state_port=args.state_port,
                           camera_port=None if args.no_camera else args.camera_port, preset=args.preset,
                           seed=args.seed, launch_period_s=args.launch_period, g1_mjcf=args.g1_model,
                           executor=args.executor, executor_params=args.executor_params)  # fmt: skip
    try:
        proc.run(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        log.info("planner messages received: %d, dropped: %d", proc.planner_received, proc.bad_messages)
        proc.close()


if __name__ == "__main__":
    main()
