"""Evaluation at scale: trials per hour and real-time factor at 1 and 2 workers and on a local Ray, and the
head camera's render cost by offscreen backend, resolution and region of interest.

    python benchmarks/eval_scale.py --trials 6 --rendered-trials 2          # throughput table
    python benchmarks/eval_scale.py --render-only --frames 40               # render options only

Throughput: the same trials (standard preset, seed 0) through ``sim.parallel`` with the in-process
worker (1), two spawned workers (2) and a local Ray with 2 CPUs; trials/hour = trials / wall time of
the run (worker start-up included), real-time factor = simulated seconds / wall seconds (all workers
together), per worker = simulated seconds / the workers' own trial wall time. Render options: each in
a fresh process (MUJOCO_GL and LP_NUM_THREADS are read when the GL library loads): the median of
``HeadRgbdCamera.capture`` (render + read back + D455 model) of the closed-loop scene with a ball 6 m
ahead, full frame and regions of interest. The machine's load (uptime) is printed with the figures.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")


def _load() -> str:
    try:
        return "load average " + " ".join(f"{x:.1f}" for x in os.getloadavg()) + f" on {os.cpu_count()} cores"
    except OSError:  # pragma: no cover
        return "load unknown"


def throughput(perception: str, trials: int, seed: int, backends: list[str]) -> list[dict]:
    from sim.evaluation import EvalConfig, PerceptionConfig
    from sim.parallel import InProcessBackend, ProcessBackend, RayBackend, WorkerSetup, make_tasks, run_tasks, sample_launches

    config = EvalConfig(trials=trials, seed=seed, perception=PerceptionConfig(mode=perception))
    setup = WorkerSetup(perception=perception, seed=seed)
    tasks = make_tasks(sample_launches(config), [()])
    out = []
    for name in backends:
        if name == "ray":
            try:
                backend = RayBackend(address=None, num_cpus=2)
            except Exception as exc:  # Ray missing
                print(f"  ray: skipped ({exc})", file=sys.stderr)
                continue
        else:
            backend = InProcessBackend() if name == "1" else ProcessBackend(int(name))
        t0 = time.perf_counter()
        rows, _ = run_tasks(backend, setup, config, tasks)
        wall = time.perf_counter() - t0
        sim = sum(r["sim_time_s"] for r in rows)
        rec = {"perception": perception, "workers": name, "trials": len(rows), "wall_s": wall,
               "trials_per_hour": 3600.0 * len(rows) / wall, "real_time_factor": sim / wall,
               "real_time_factor_per_worker": sim / sum(r["wall_time_s"] for r in rows),
               "hits": sum(r["hit"] for r in rows), "returns": sum(r["returned"] for r in rows)}  # fmt: skip
        print(f"  {perception:8s} workers={name:3s} {len(rows)} trials in {wall:6.1f} s: {rec['trials_per_hour']:6.0f} trials/h, "
              f"RTF {rec['real_time_factor']:.2f}x (per worker {rec['real_time_factor_per_worker']:.2f}x)  [{_load()}]", file=sys.stderr)  # fmt: skip
        out.append(rec)
    return out


def _render_child(frames: int) -> None:
    """In a fresh process: capture times [ms] of the head camera for each region setting (JSON on stdout)."""
    import mujoco
    import numpy as np

    from sim.rendered_perception import roi_around
    from sim.rgbd_camera import HeadRgbdCamera, RgbdCameraConfig
    from sim.scene import HEAD_CAMERA, SceneConfig
    from sim.world import SimWorld

    world = SimWorld(SceneConfig())
    world.reset()
    T = world.head_camera_pose()
    world.set_ball(T[:3, :3] @ np.array([0.2, 0.1, 6.0]) + T[:3, 3], np.zeros(3))
    mujoco.mj_forward(world.model, world.data)
    res = {}
    for label, (w, h, roi) in {"full 848x480": (848, 480, None), "full 424x240": (424, 240, None),
                               "roi 224 of 848x480": (848, 480, 224), "roi 160 of 848x480": (848, 480, 160)}.items():  # fmt: skip
        cam = HeadRgbdCamera(world.model, HEAD_CAMERA, RgbdCameraConfig(width=w, height=h), seed=0)
        K = cam.intrinsics
        box = None if roi is None else roi_around((K.fx * 0.2 / 6 + K.cx, K.fy * 0.1 / 6 + K.cy), roi, w, h)
        times = []
        for _ in range(frames):
            t0 = time.perf_counter()
            cam.capture(world.data, roi_px=box)
            times.append(1e3 * (time.perf_counter() - t0))
        res[label] = float(np.median(times[2:] or times))
        cam.close()
    print(json.dumps(res))


def render_options(frames: int) -> list[dict]:
    out = []
    for gl in ("egl", "osmesa"):
        for threads in (None, "1"):
            env = {**os.environ, "MUJOCO_GL": gl}
            env.pop("LP_NUM_THREADS", None)
            if threads:
                env["LP_NUM_THREADS"] = threads
            p = subprocess.run([sys.executable, __file__, "--render-child", str(frames)], env=env, capture_output=True, text=True)
            if p.returncode != 0:
                print(f"  {gl} LP_NUM_THREADS={threads}: failed: {p.stderr.strip().splitlines()[-1:]}", file=sys.stderr)
                continue
            res = json.loads(p.stdout.strip().splitlines()[-1])
            rec = {"MUJOCO_GL": gl, "LP_NUM_THREADS": threads or "default", "capture_ms": res}
            print(f"  {gl:6s} LP_NUM_THREADS={threads or 'default':7s} " + "  ".join(f"{k}: {v:5.1f} ms" for k, v in res.items())
                  + f"  [{_load()}]", file=sys.stderr)  # fmt: skip
            out.append(rec)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=6, help="noisy trials per backend")
    ap.add_argument("--rendered-trials", type=int, default=2, help="rendered trials per backend (0: skip)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--backends", default="1,2,ray", help="comma list of 1, 2 (processes) and ray")
    ap.add_argument("--frames", type=int, default=30, help="frames per render option (0: skip)")
    ap.add_argument("--render-only", action="store_true")
    ap.add_argument("--render-child", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--json", default=None, help="write the figures here")
    args = ap.parse_args()
    if args.render_child is not None:
        _render_child(args.render_child)
        return
    print(f"machine: {_load()}", file=sys.stderr)
    figures: dict = {}
    if args.frames > 0:
        print("head camera capture (render + read back + D455 model), median:", file=sys.stderr)
        figures["render"] = render_options(args.frames)
    if not args.render_only:
        backends = [b.strip() for b in args.backends.split(",") if b.strip()]
        print("throughput:", file=sys.stderr)
        figures["throughput"] = throughput("noisy", args.trials, args.seed, backends)
        if args.rendered_trials > 0:
            figures["throughput"] += throughput("rendered", args.rendered_trials, args.seed, backends)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(figures, f, indent=2)


if __name__ == "__main__":
    main()
