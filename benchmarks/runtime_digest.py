"""Lockstep fingerprint of the runtime: a SHA-256 over every SONIC planner message it publishes for standard launches.

Two commits whose runtimes schedule, plan and command the same way print the same digest, so a
refactor of the scheduler can show that lockstep results did not change. Uses only the public
Runtime API, so it runs against older commits too:
``PYTHONPATH=<checkout> python benchmarks/runtime_digest.py --seed 0 --launches 3``.
"""
from __future__ import annotations

import argparse
import hashlib

from cyboracket_console.runtime import commands as C
from cyboracket_console.runtime.backends import SimBackend, SimBackendConfig
from cyboracket_console.runtime.loops import Runtime
from pipeline.core import racket_reach_region
from pipeline.sonic.protocol import encode_planner


def main(*, seed: int = 0, launches: int = 3, perception: str = "noisy") -> None:
    """seed: the ball machine's and the noise's seed; launches: standard-preset balls; perception: truth|noisy."""
    backend = SimBackend(SimBackendConfig(perception=perception, seed=seed))
    digest, count = hashlib.sha256(), 0
    publish = backend.publish

    def publish_and_hash(message) -> None:
        nonlocal count
        digest.update(encode_planner(message))
        count += 1
        publish(message)

    backend.publish = publish_and_hash
    with Runtime(backend, reach=racket_reach_region(backend.kinematics)) as rt:
        rt.submit(C.Start())
        rt.submit(C.Launch(preset="standard", count=launches, interval_s=0.5))
        rt.run_until(lambda r: r.snapshot().stats.trials >= launches, launches * 8.0)
        outcomes = [o["outcome"] for o in rt.builder.outcomes]
    print(f"seed {seed}, {launches} launches, {perception}: {count} messages, sha256 {digest.hexdigest()}; outcomes {outcomes}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--launches", type=int, default=3)
    parser.add_argument("--perception", choices=("truth", "noisy"), default="noisy")
    a = parser.parse_args()
    main(seed=a.seed, launches=a.launches, perception=a.perception)
