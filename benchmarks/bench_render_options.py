"""What else pybullet offers for a 100 x 100 camera image on this machine, and whether it keeps the image.

One camera of an N-drone LT world at its first step (the world's own view and projection
matrices, light and flags: :func:`flycam_world.pybullet.cameras.render_rgb`). Each option is timed
``--repeats`` times (best and median ms per image) and its image compared pixel for pixel with
ours: TinyRenderer with and without the segmentation mask, with pybullet's default light, and
OpenGL through pybullet's EGL plugin (on a machine without a GPU that is Mesa's llvmpipe; skipped
with a note when the plugin does not load).

    source launch_scripts/env.sh
    python benchmarks/bench_render_options.py [--n 6] [--repeats 60]
"""

from __future__ import annotations

import argparse
import pkgutil
import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pybullet as p
from numpy.typing import NDArray

from flycam_world.core.world import WorldConfig
from flycam_world.pybullet import cameras
from flycam_world.pybullet.world import World

__all__ = ["main"]

_MS_PER_S = 1000.0


def _time(render: Callable[[], Any], repeats: int) -> tuple[float, float, Any]:
    """(best ms, median ms, last result) of ``repeats`` calls."""
    seconds = []
    result = None
    for _ in range(repeats):
        start = time.perf_counter()
        result = render()
        seconds.append(time.perf_counter() - start)
    return _MS_PER_S * min(seconds), _MS_PER_S * statistics.median(seconds), result


def _rgb(result: Any, size: int) -> NDArray[np.uint8]:
    return np.asarray(result[2], dtype=np.uint8).reshape(size, size, 4)[:, :, :3]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=6, help="drones in the world (default 6)")
    parser.add_argument("--repeats", type=int, default=60, help="renders per option (default 60)")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    with World(WorldConfig(n_cameras=args.n, steps=10)) as world:
        truth = world.sense(images=False).ground_truth
        eye, rotation = truth.drone_positions[0], truth.camera_rotations[0]
        client, model = world.client_id, world.camera
        size = model.image_size
        matrices = {
            "viewMatrix": list(cameras.view_matrix(eye, rotation, client)),
            "projectionMatrix": list(cameras.projection_matrix(model, client)),
        }
        light = {
            "shadow": 0, "lightDirection": list(cameras.LIGHT_DIRECTION), "lightColor": list(cameras.LIGHT_COLOR),
            "lightDistance": cameras.LIGHT_DISTANCE_M, "lightAmbientCoeff": cameras.LIGHT_AMBIENT_COEFF,
            "lightDiffuseCoeff": cameras.LIGHT_DIFFUSE_COEFF, "lightSpecularCoeff": cameras.LIGHT_SPECULAR_COEFF,
        }
        ours = cameras.render_rgb(client, eye, rotation, model)

        def tiny(flags: int, with_light: bool) -> Callable[[], Any]:
            return lambda: p.getCameraImage(size, size, renderer=p.ER_TINY_RENDERER, flags=flags,
                                            physicsClientId=client, **matrices, **(light if with_light else {}))

        options: list[tuple[str, Callable[[], Any]]] = [
            ("TinyRenderer, flycam's settings (no segmentation mask)", tiny(p.ER_NO_SEGMENTATION_MASK, True)),
            ("TinyRenderer with the segmentation mask", tiny(0, True)),
            ("TinyRenderer, pybullet's default light", tiny(p.ER_NO_SEGMENTATION_MASK, False)),
        ]
        print(f"pybullet numpy support: {bool(p.isNumpyEnabled())}; {args.repeats} renders of a {size}x{size} "
              f"camera per option")
        print(f"{'option':<58} {'best ms':>8} {'median ms':>10}  pixels differing from flycam's image")
        best, median, _ = _time(lambda: cameras.render_rgb(client, eye, rotation, model), args.repeats)
        print(f"{'render_rgb (what the world calls)':<58} {best:>8.2f} {median:>10.2f}  0")
        for name, render in options:
            best, median, result = _time(render, args.repeats)
            differing = int((_rgb(result, size) != ours).any(axis=2).sum())
            print(f"{name:<58} {best:>8.2f} {median:>10.2f}  {differing} of {size * size}")
        egl = pkgutil.get_loader("eglRenderer")
        plugin = p.loadPlugin(egl.get_filename(), "_eglRendererPlugin", physicsClientId=client) if egl else -1
        if plugin < 0:
            print("OpenGL (EGL plugin): not available on this machine")
            return 0
        try:
            best, median, result = _time(
                lambda: p.getCameraImage(size, size, renderer=p.ER_BULLET_HARDWARE_OPENGL,
                                         flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=client, **matrices, **light),
                args.repeats)
            differing = int((_rgb(result, size) != ours).any(axis=2).sum())
            print(f"{'OpenGL through the EGL plugin':<58} {best:>8.2f} {median:>10.2f}  {differing} of {size * size}")
        finally:
            p.unloadPlugin(plugin, physicsClientId=client)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
