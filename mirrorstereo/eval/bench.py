"""Speed benchmarks: medians and spread over repeated runs, printed as a table and returned as a dict.

Speed targets are checked here, never in timed unit tests.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def time_call(fn: Callable[[], object], repeats: int, warmup: int = 1) -> dict[str, float]:
    """Median, 10th and 90th percentile wall time of ``fn()`` over ``repeats`` runs, seconds."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    t = np.asarray(times)
    return {"median_s": float(np.median(t)), "p10_s": float(np.percentile(t, 10)),
            "p90_s": float(np.percentile(t, 90)), "repeats": repeats}


def print_table(rows: list[tuple[str, dict[str, float]]]) -> None:
    """Print timing rows as an aligned table of milliseconds and frames per second."""
    print(f"{'stage':<34} {'median ms':>10} {'p10 ms':>8} {'p90 ms':>8} {'fps':>7}")
    for name, t in rows:
        print(f"{name:<34} {1e3 * t['median_s']:>10.1f} {1e3 * t['p10_s']:>8.1f} {1e3 * t['p90_s']:>8.1f} "
              f"{1.0 / t['median_s']:>7.1f}")


def bench_sim(rig, repeats: int = 20) -> dict[str, dict[str, float]]:
    """Time the ray tracer on the shipped default scene at the rig's resolution, no supersampling.

    Other processes share the cores, so the load average is printed with the table: compare runs made
    under similar load only.
    """
    import os

    from mirrorstereo.config import resolve_config
    from mirrorstereo.sim.raytrace import mirror_rays
    from mirrorstereo.sim.render import RenderOptions, render
    from mirrorstereo.sim.scene import load_scene

    scene = load_scene(resolve_config("default", "scene"))
    t0 = time.perf_counter()
    rays = mirror_rays(rig, 1)
    _ = rays.rows, rays.groups  # the other per-rig caches (ray rows, tile cones) belong to the setup too
    setup = time.perf_counter() - t0
    load_before = os.getloadavg()[0]
    results = {}
    for threads in (1, 2):
        options = RenderOptions(threads=threads)
        results[f"render {rig.camera.resolution[0]}x{rig.camera.resolution[1]}, {threads} thread(s)"] = \
            time_call(lambda: render(rig, scene, options), repeats)
    print(f"rig {rig.name!r}: mirror rays traced once in {1e3 * setup:.0f} ms (cached per rig)")
    print(f"1-min load average {load_before:.2f} before, {os.getloadavg()[0]:.2f} after, on {os.cpu_count()} cores")
    print_table(list(results.items()))
    return results
