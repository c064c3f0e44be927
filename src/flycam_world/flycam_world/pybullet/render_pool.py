"""Render worker processes: the world's camera images drawn in parallel, bit for bit the same.

Rendering is the part of a world step that splits cleanly: the image of camera i depends only on
its pose and on where the visible bodies are (ground, target and the drones' boxes, which the
TinyRenderer draws from their collision shapes; :mod:`.core.scene`). Each worker is a separate
process (``forkserver`` or ``spawn`` start method, never ``fork``: the world process runs DDS
threads) holding its own pybullet ``p.DIRECT`` client with a replica of the world's scene built
by :func:`~flycam_world.core.scene.build_render_replica` (the world's own scene-building
functions) and renders with :func:`~flycam_world.core.cameras.render_rgb`, the same function as
serial rendering. Same float64 inputs, same bodies, same deterministic TinyRenderer: same pixels.

Protocol, one duplex pipe per worker. The owner sends ``("render", batch, scene_pose, jobs)``
with a :class:`~flycam_world.core.scene.ScenePose` and ``jobs = [(index, camera_centre,
camera_rotation), ...]`` (world frame; rotation optical to world), or ``("stop",)``. Camera
``index`` goes to worker ``index % workers``. A worker places its bodies, renders its cameras in
order and sends each image as soon as it is done (a small header plus the H x W x 3 bytes, about
30 kB for 100 x 100: a pipe costs tens of microseconds at this size against milliseconds of
rendering, and leaves nothing to unlink), so the owner can publish image by image
(:meth:`RenderPool.results`).

Clean-up: :meth:`RenderPool.close` (also the context manager and the owner's ``World.close``)
asks every worker to stop, then terminates and finally kills the ones that do not. Workers ignore
SIGINT (a Ctrl-C reaches the whole process group; the owner stops them in order) and leave by
themselves when the owner's end of the pipe closes, so they do not outlive an owner that was
killed (SIGTERM without handler, SIGKILL). The workers are daemonic as well.

Pure core: multiprocessing, numpy, pybullet; no rclpy.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import multiprocessing.connection as mpc
import os
import signal
import struct
import tempfile
import time
import traceback
from collections.abc import Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flycam_agent.common.geometry import FloatArray
from flycam_world.pybullet._pybullet import p
from flycam_world.pybullet.cameras import CameraModel, render_rgb
from flycam_world.pybullet.scene import ScenePose, VisualScene, build_render_replica, place_bodies

__all__ = [
    "AUTO_RENDER_WORKERS",
    "RENDER_WORKERS_ENV",
    "START_METHODS",
    "RenderPool",
    "RenderPoolError",
    "default_render_workers",
    "render_workers_setting",
]

#: multiprocessing start methods a pool may use (not "fork": the owner may run DDS threads)
START_METHODS = ("forkserver", "spawn")
#: value of the world node's ``render_workers`` parameter that asks for :func:`default_render_workers`
AUTO_RENDER_WORKERS = -1
#: most render workers worth running: one per core; more only add context switches (docs/PERFORMANCE.md)
MAX_DEFAULT_WORKERS = 2
#: seconds a worker may take to start (imports, scene) before the pool gives up on it
START_TIMEOUT_S = 60.0
#: seconds without any reply from a busy worker before the pool declares it hung
REPLY_TIMEOUT_S = 30.0
#: seconds :meth:`RenderPool.close` waits for the workers to stop by themselves, then after SIGTERM
STOP_TIMEOUT_S = 2.0
TERMINATE_TIMEOUT_S = 1.0

_HEADER = struct.Struct("<cqi")  # kind, batch, camera index (READY: the worker's pid)
_READY = b"R"
_IMAGE = b"I"
_ERROR = b"E"


#: environment variable read when the ``render_workers`` setting is AUTO_RENDER_WORKERS (-1)
RENDER_WORKERS_ENV = "FLYCAM_RENDER_WORKERS"


def render_workers_setting(parameter: int, n_cameras: int, environ: dict[str, str] | None = None) -> int:
    """Number of render workers for the ``render_workers`` parameter value.

    ``>= 0``: that many. ``-1`` (AUTO): ``$FLYCAM_RENDER_WORKERS`` if set (an integer >= 0; a way
    for launch scripts and benchmarks to choose without a params-file entry), else
    :func:`default_render_workers`. ValueError on anything else.
    """
    env = os.environ if environ is None else environ
    if parameter == AUTO_RENDER_WORKERS:
        text = env.get(RENDER_WORKERS_ENV, "").strip()
        if not text:
            return default_render_workers(n_cameras)
        try:
            value = int(text)
        except ValueError as err:
            raise ValueError(f"{RENDER_WORKERS_ENV}={text!r} is not an integer >= 0") from err
        if value < 0:
            raise ValueError(f"{RENDER_WORKERS_ENV}={text!r} is not an integer >= 0")
        return value
    if parameter < 0:
        raise ValueError(f"render_workers={parameter} must be >= 0, or {AUTO_RENDER_WORKERS} for the default")
    return parameter


class RenderPoolError(RuntimeError):
    """A render worker failed, died or stopped answering."""


def default_render_workers(n_cameras: int, cpu_count: int | None = None) -> int:
    """The pool size used when the world node's ``render_workers`` is ``AUTO_RENDER_WORKERS`` (-1).

    One worker per core, at most :data:`MAX_DEFAULT_WORKERS` and at most one per camera; 0 (render
    in the world process) on a single core, where workers would only add copies and switches.
    Measured on the 2-core machine of this project: docs/PERFORMANCE.md.
    """
    if isinstance(n_cameras, bool) or not isinstance(n_cameras, int) or n_cameras < 1:
        raise ValueError(f"default_render_workers: n_cameras must be a positive integer, got {n_cameras!r}")
    cpus = os.cpu_count() if cpu_count is None else cpu_count
    if cpus is None or cpus < 2:
        return 0
    return min(cpus, MAX_DEFAULT_WORKERS, n_cameras)


def _worker_main(conn: mpc.Connection, scene: VisualScene, camera: CameraModel) -> None:
    """Entry point of a render worker process."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        client = p.connect(p.DIRECT)
        try:
            # pybullet reads the texture file when it loads it: the directory can go at once, so a
            # worker that is terminated or killed leaves nothing behind
            with tempfile.TemporaryDirectory(prefix="flycam_render_") as texture_dir:
                target_id, drone_ids = build_render_replica(client, scene, Path(texture_dir))
            conn.send_bytes(_HEADER.pack(_READY, -1, os.getpid()))
            _serve(conn, client, target_id, drone_ids, camera)
        finally:
            p.disconnect(physicsClientId=client)
    except (EOFError, OSError):
        pass  # the owner is gone (or closed the pipe): nothing to report to
    except Exception:  # reported to the owner, which raises RenderPoolError
        with contextlib.suppress(OSError):
            conn.send_bytes(_HEADER.pack(_ERROR, -1, -1) + traceback.format_exc().encode())
    finally:
        conn.close()


def _serve(
    conn: mpc.Connection, client: int, target_id: int, drone_ids: tuple[int, ...], camera: CameraModel
) -> None:
    """Answer render requests until ``("stop",)`` or the end of the pipe."""
    while True:
        message = conn.recv()
        if message[0] == "stop":
            return
        _, batch, pose, jobs = message
        place_bodies(client, target_id, drone_ids, pose)
        for index, eye, rotation in jobs:
            image = render_rgb(client, eye, rotation, camera)
            conn.send_bytes(_HEADER.pack(_IMAGE, batch, index) + image.tobytes())


class RenderPool:
    """``workers`` processes that render camera images of one scene, one batch (one step) at a time.

    Args:
        scene: the visible bodies (ground, target) every worker builds.
        camera: the intrinsics of every camera.
        workers: number of worker processes (>= 1).
        start_method: "forkserver" (default: the workers fork from a small server that imported
            only this module, not the owner's rclpy) or "spawn".

    The workers start in the background; :meth:`ready` tells when all have built their scene,
    and a batch submitted before that simply waits for them. Use as a context manager, or call
    :meth:`close`.
    """

    def __init__(
        self, scene: VisualScene, camera: CameraModel, workers: int, *, start_method: str = "forkserver"
    ) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(f"RenderPool: workers must be an integer >= 1, got {workers!r}")
        if start_method not in START_METHODS:
            raise ValueError(f"RenderPool: start_method must be one of {START_METHODS}, got {start_method!r}")
        self.scene = scene
        self.camera = camera
        self._closed = False
        self._conns: list[mpc.Connection] = []
        self._procs: list[Any] = []
        self._ready: list[bool] = []
        self._batch = 0
        self._outstanding: set[int] = set()  # camera indices of the current batch not yet received
        self._received: dict[int, NDArray[np.uint8]] = {}  # received, not yet handed out by results()
        self._image_bytes = camera.image_size * camera.image_size * 3
        context: Any = mp.get_context(start_method)
        if start_method == "forkserver":
            context.set_forkserver_preload([__name__])
        try:
            for number in range(workers):
                ours, theirs = context.Pipe(duplex=True)
                proc = context.Process(
                    target=_worker_main, args=(theirs, scene, camera), name=f"flycam-render-{number}", daemon=True
                )
                proc.start()
                theirs.close()  # the worker holds its end; ours alone tells it when we are gone
                self._conns.append(ours)
                self._procs.append(proc)
                self._ready.append(False)
        except Exception:
            self.close()
            raise

    # ------------------------------------------------------------------ state
    @property
    def workers(self) -> int:
        """Number of worker processes."""
        return len(self._procs)

    @property
    def pids(self) -> tuple[int, ...]:
        """Process ids of the workers."""
        return tuple(int(proc.pid) for proc in self._procs)

    @property
    def closed(self) -> bool:
        """True once :meth:`close` has run."""
        return self._closed

    def _require_open(self) -> None:
        if self._closed:
            raise RenderPoolError("RenderPool is closed")

    def ready(self) -> bool:
        """True when every worker has built its scene (reads what has arrived; never blocks)."""
        self._require_open()
        for number, conn in enumerate(self._conns):
            while not self._ready[number] and conn.poll(0):
                self._receive(number)
        return all(self._ready)

    def wait_ready(self, timeout_s: float = START_TIMEOUT_S) -> None:
        """Block until every worker has built its scene; :class:`RenderPoolError` after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while not self.ready():
            left = deadline - time.monotonic()
            if left <= 0.0:
                waiting = [pid for pid, ok in zip(self.pids, self._ready, strict=True) if not ok]
                raise RenderPoolError(f"render workers {waiting} not ready after {timeout_s:.1f} s")
            self._check_alive()
            pending = [c for c, ok in zip(self._conns, self._ready, strict=True) if not ok]
            mpc.wait(pending, timeout=min(left, 0.1))

    # ------------------------------------------------------------------ rendering
    def submit(self, scene_pose: ScenePose, poses: Sequence[tuple[FloatArray, FloatArray]]) -> None:
        """Start rendering one step: the bodies at ``scene_pose`` and ``poses[index] = (camera
        centre [m, world], rotation optical -> world (3, 3))``. Returns at once.

        A batch whose results were not all collected is drained (and its images dropped) first.
        """
        self._require_open()
        if scene_pose.drone_positions.shape[0] != self.scene.drone_count:
            raise ValueError(
                f"RenderPool.submit: a pose of {scene_pose.drone_positions.shape[0]} drones for a scene of "
                f"{self.scene.drone_count}"
            )
        jobs: list[list[tuple[int, FloatArray, FloatArray]]] = [[] for _ in self._conns]
        for index, (eye, rotation) in enumerate(poses):
            centre = np.array(eye, dtype=float)
            rot = np.array(rotation, dtype=float)
            finite = centre.shape == (3,) and rot.shape == (3, 3) and np.all(np.isfinite(centre))
            if not (finite and np.all(np.isfinite(rot))):
                raise ValueError(
                    f"RenderPool.submit: pose {index} must be a finite 3-vector [m] and a finite 3x3 rotation, "
                    f"got shapes {centre.shape} and {rot.shape}"
                )
            jobs[index % len(self._conns)].append((index, centre, rot))
        if self._outstanding:
            for _ in self.results():
                pass
        self._received.clear()
        self._batch += 1
        for number, work in enumerate(jobs):
            if work:
                self._send(number, ("render", self._batch, scene_pose, work))
        self._outstanding = {index for work in jobs for index, _, _ in work}

    def results(self) -> Iterator[tuple[int, NDArray[np.uint8]]]:
        """The submitted batch's images as ``(index, RGB uint8 (H, W, 3))``, in the order they are done.

        Stops when the whole batch has been handed out; a later call continues where an
        abandoned one stopped.
        """
        self._require_open()
        while self._received or self._outstanding:
            while self._received:
                index = next(iter(self._received))
                yield index, self._received.pop(index)
            if not self._outstanding:
                return
            self._wait_for_replies()

    def render(
        self, scene_pose: ScenePose, poses: Sequence[tuple[FloatArray, FloatArray]]
    ) -> list[NDArray[np.uint8]]:
        """Render one batch and wait for it: the images in the order of ``poses``."""
        self.submit(scene_pose, poses)
        images = dict(self.results())
        return [images[index] for index in range(len(poses))]

    # ------------------------------------------------------------------ pipes
    def _send(self, number: int, message: tuple[Any, ...]) -> None:
        try:
            self._conns[number].send(message)
        except OSError as err:
            proc = self._procs[number]
            proc.join(TERMINATE_TIMEOUT_S)
            raise RenderPoolError(f"render worker {proc.pid} died (exit code {proc.exitcode}; {err})") from err

    def _wait_for_replies(self) -> None:
        """Receive every message that is there, waiting for at least one (with a timeout)."""
        timeout = REPLY_TIMEOUT_S if all(self._ready) else START_TIMEOUT_S
        waiting = mpc.wait(self._conns, timeout=timeout)
        if not waiting:
            self._check_alive()
            raise RenderPoolError(
                f"render workers {list(self.pids)} sent nothing for {timeout:.0f} s "
                f"({len(self._outstanding)} images of batch {self._batch} outstanding)"
            )
        for number, conn in enumerate(self._conns):
            if conn in waiting:
                while conn.poll(0):
                    self._receive(number)

    def _receive(self, number: int) -> None:
        """Read one message of worker ``number``."""
        conn = self._conns[number]
        try:
            data = conn.recv_bytes()
        except (EOFError, OSError) as err:
            proc = self._procs[number]
            proc.join(TERMINATE_TIMEOUT_S)
            raise RenderPoolError(f"render worker {proc.pid} died (exit code {proc.exitcode})") from err
        kind, batch, index = _HEADER.unpack_from(data)
        payload = data[_HEADER.size:]
        if kind == _READY:
            self._ready[number] = True
        elif kind == _ERROR:
            details = payload.decode(errors="replace")
            raise RenderPoolError(f"render worker {self._procs[number].pid} failed:\n{details}")
        elif kind == _IMAGE:
            if batch != self._batch or index not in self._outstanding:
                return  # an image of an abandoned batch: dropped
            if len(payload) != self._image_bytes:
                raise RenderPoolError(
                    f"render worker {self._procs[number].pid} sent {len(payload)} bytes for an image of "
                    f"{self._image_bytes} bytes"
                )
            size = self.camera.image_size
            self._outstanding.discard(index)
            self._received[index] = np.frombuffer(payload, dtype=np.uint8).reshape(size, size, 3).copy()
        else:
            raise RenderPoolError(f"render worker {self._procs[number].pid} sent an unknown message kind {kind!r}")

    def _check_alive(self) -> None:
        for proc in self._procs:
            if not proc.is_alive():
                raise RenderPoolError(f"render worker {proc.pid} exited (exit code {proc.exitcode})")

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Stop every worker: ask, then SIGTERM, then SIGKILL; close the pipes (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for conn in self._conns:
            with contextlib.suppress(OSError, ValueError):  # that worker is gone already
                conn.send(("stop",))
        deadline = time.monotonic() + STOP_TIMEOUT_S
        open_conns = list(self._conns)
        while open_conns and any(proc.is_alive() for proc in self._procs) and time.monotonic() < deadline:
            # drain: a worker blocked on a full pipe must be able to finish its batch and see "stop"
            ready = mpc.wait(open_conns, timeout=0.05)
            for conn in [c for c in open_conns if c in ready]:
                try:
                    conn.recv_bytes()
                except (EOFError, OSError):
                    open_conns.remove(conn)
        for proc in self._procs:
            proc.join(max(0.0, deadline - time.monotonic()))
            if proc.is_alive():
                proc.terminate()
                proc.join(TERMINATE_TIMEOUT_S)
            if proc.is_alive():
                proc.kill()
                proc.join(TERMINATE_TIMEOUT_S)
        for conn in self._conns:
            conn.close()
        self._outstanding.clear()
        self._received.clear()

    def __enter__(self) -> RenderPool:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def __del__(self) -> None:
        if not getattr(self, "_closed", True):
            with contextlib.suppress(Exception):  # never raise from a finaliser
                self.close()
