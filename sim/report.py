"""Run outputs: metrics JSON, per-step CSV, figures and video, each written atomically (temporary file +
rename); the plots themselves are in :mod:`sim.plots`.

``metrics.json`` is deterministic for a scenario and seed: keys sorted, floats rounded, no wall-clock
times (those go to ``timing.json``), so two runs of the same seed give byte-identical files.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import platform
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from unimask.fileio import atomic_write

__all__ = ["versions", "write_json", "write_csv", "write_text", "save_figure", "VideoWriter"]


# The installed distributions whose versions decide a run's numbers (physics, IK and its QP solver, the model,
# the arithmetic, the statistics, the environment API, the exported runtime when present).
_VERSIONED = ("unimask-sim", "mujoco", "mink", "daqp", "torch", "numpy", "scipy", "gymnasium", "onnxruntime")


def versions() -> dict[str, str]:
    """Versions of the packages that decide a run's numbers, from their installed metadata (mink, for one,
    has no ``__version__``); a package that is not installed is left out."""
    from importlib.metadata import PackageNotFoundError, version

    found = {"python": platform.python_version()}
    for name in _VERSIONED:
        try:
            found[name.replace("-", "_")] = version(name)
        except PackageNotFoundError:
            continue
    torch = sys.modules.get("torch")
    if torch is not None:  # the build too (+cpu, +cu130), which a CUDA wheel's metadata leaves out
        found["torch"] = torch.__version__
    return found


def _atomic_write(path: Path, write) -> None:
    atomic_write(path, write)  # a failure leaves neither a half file nor a temporary one


def _clean(value):
    """JSON-ready: numpy scalars to Python, floats rounded to 6 digits, NaN/inf to null."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return round(float(value), 6) if math.isfinite(value) else None
    return value


def write_text(path: str | Path, text: str) -> None:
    _atomic_write(Path(path), lambda tmp: tmp.write_text(text))


def write_json(path: str | Path, data: dict) -> None:
    text = json.dumps(_clean(data), indent=2, sort_keys=True) + "\n"
    _atomic_write(Path(path), lambda tmp: tmp.write_text(text))


def write_csv(path: str | Path, rows: Sequence[dict]) -> None:
    """Rows of dicts as CSV; the columns are every key in first-seen order, empty where a row lacks one."""
    buffer = io.StringIO()
    if rows:
        columns = list(dict.fromkeys(k for row in rows for k in row))
        writer = csv.DictWriter(buffer, fieldnames=columns, restval="", lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    _atomic_write(Path(path), lambda tmp: tmp.write_text(buffer.getvalue()))


def save_figure(fig, path: Path) -> None:
    _atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))


GHOST_NOW_RGBA = (0.1, 0.85, 0.95, 0.85)
GHOST_AHEAD_RGBA = (0.65, 0.3, 1.0, 0.6)


def _write_caption(frame: np.ndarray, lines: Sequence[str]) -> np.ndarray:
    """``lines`` in white on a dark box in the frame's top-left corner (Pillow's built-in font)."""
    if not lines:
        return frame
    from PIL import Image, ImageDraw

    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image, "RGBA")
    width = max(draw.textlength(line) for line in lines)
    draw.rectangle((4, 4, 12 + width, 8 + 12 * len(lines)), fill=(0, 0, 0, 150))
    for i, line in enumerate(lines):
        draw.text((8, 6 + 12 * i), line, fill=(255, 255, 255, 255))
    return np.asarray(image)


class VideoWriter:
    """MP4 from MuJoCo's offscreen renderer: the scene (human, robot) plus the prediction as a ghost.

    The ghost is drawn as spheres added to the rendered scene only (the model is untouched): the
    reconstruction of now in cyan, the forecast frame the task acts on in translucent violet; a caption
    (time, phase, outcome, hidden limbs) sits in the top-left corner. With
    ``views`` (the perception's :class:`sim.occlusion.Camera` s), each frame also shows, side by side, what
    each camera sees from its pose and vertical field of view, the true joints it saw drawn green and the
    ones it did not see red. Needs an OpenGL context without a screen: ``import sim`` picks EGL or
    OSMesa when ``MUJOCO_GL`` is unset and there is no display.
    """

    def __init__(self, path: str | Path, model, *, fps: float, camera: str = "overview", width: int = 640,
                 height: int = 480, views=()) -> None:
        import imageio.v2 as imageio
        import mujoco

        from sim.offscreen import renderer as offscreen_renderer

        self._mujoco = mujoco
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(f".{self.path.stem}.tmp.mp4")
        self.model = model
        self.renderer = offscreen_renderer(model, height, width)
        self.camera = camera
        self.views = list(views)
        self._writer = imageio.get_writer(self._tmp, fps=fps, codec="libx264", quality=7, macro_block_size=8)

    def _sphere(self, pos: np.ndarray, rgba: tuple, radius: float) -> None:
        scene = self.renderer.scene
        if scene.ngeom >= scene.maxgeom:
            return
        geom = scene.geoms[scene.ngeom]
        self._mujoco.mjv_initGeom(geom, self._mujoco.mjtGeom.mjGEOM_SPHERE, np.array([radius, 0, 0]),
                                  np.asarray(pos, dtype=np.float64), np.eye(3).reshape(-1), np.array(rgba, np.float32))
        scene.ngeom += 1

    def add_frame(self, data, now: np.ndarray | None = None, ahead: np.ndarray | None = None,
                  truth: np.ndarray | None = None, seen_by: dict | None = None, caption: Sequence[str] = ()) -> None:
        """One frame: the scene with the ghost (``now`` cyan, the forecast ``ahead`` violet: colours no body
        part has), the cameras' views beside it, and the ``caption`` lines written over its top-left corner."""
        self.renderer.update_scene(data, camera=self.camera)
        for points, rgba, radius in ((now, GHOST_NOW_RGBA, 0.03), (ahead, GHOST_AHEAD_RGBA, 0.04)):
            if points is not None:
                for p in points:
                    if np.isfinite(p).all():
                        self._sphere(p, rgba, radius)
        frames = [_write_caption(self.renderer.render(), caption)]
        for view in self.views:
            frames.append(self._camera_view(data, view, truth, (seen_by or {}).get(view.name)))
        self._writer.append_data(np.concatenate(frames, axis=1))

    def _camera_view(self, data, view, truth: np.ndarray | None, seen: np.ndarray | None) -> np.ndarray:
        """What ``view`` sees: a free camera at its pose (MuJoCo's free cameras look along azimuth and
        elevation from a look-at point), its vertical field of view, the joints it saw green, the rest red."""
        mujoco = self._mujoco
        origin, rotation = view.pose(data)
        forward = rotation[:, 2]
        free = mujoco.MjvCamera()
        free.type = mujoco.mjtCamera.mjCAMERA_FREE
        free.lookat[:], free.distance = origin + forward, 1.0
        free.azimuth = float(np.degrees(np.arctan2(forward[1], forward[0])))
        free.elevation = float(np.degrees(np.arcsin(np.clip(forward[2], -1.0, 1.0))))
        fovy = self.model.vis.global_.fovy
        if view.half_tan is not None:
            self.model.vis.global_.fovy = float(np.degrees(2.0 * np.arctan(view.half_tan[1])))
        try:
            self.renderer.update_scene(data, camera=free)
            if truth is not None and seen is not None:
                for point, saw in zip(truth, seen):
                    self._sphere(point, (0.2, 0.9, 0.3, 1.0) if saw else (0.95, 0.15, 0.15, 1.0), 0.05)
            return self.renderer.render()
        finally:
            self.model.vis.global_.fovy = fovy

    def close(self) -> Path:
        self._writer.close()
        self.renderer.close()
        self._tmp.replace(self.path)
        return self.path

    def discard(self) -> None:
        """Close without keeping anything (the run failed or was interrupted)."""
        with contextlib.suppress(Exception):
            self._writer.close()
            self.renderer.close()
        self._tmp.unlink(missing_ok=True)
