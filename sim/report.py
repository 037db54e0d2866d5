"""Run outputs: metrics JSON, per-step CSV, plots and video, each written atomically (temporary file + rename).

``metrics.json`` is deterministic for a scenario and seed: keys sorted, floats rounded, no wall-clock
times (those go to ``timing.json``), so two runs of the same seed give byte-identical files.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import platform
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from unimask.fileio import atomic_write

__all__ = ["versions", "write_json", "write_csv", "write_text", "plot_run", "plot_sweep", "VideoWriter"]


def versions() -> dict[str, str]:
    """Versions of the packages that decide a run's numbers."""
    import mink
    import mujoco
    import torch

    import unimask

    return {"unimask_sim": unimask.__version__, "mujoco": mujoco.__version__, "mink": getattr(mink, "__version__", "?"),
            "torch": torch.__version__, "numpy": np.__version__, "python": platform.python_version()}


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


def _save(fig, path: Path) -> None:
    _atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))


def plot_run(out_dir: str | Path, rows: Sequence[dict], metrics: dict, error_key: str, error_label: str) -> list[Path]:
    """error_over_time.png (``error_key`` of each step) and error_vs_horizon.png (open-loop forecast)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    t = np.array([r["t"] for r in rows], dtype=float)
    err = np.array([np.nan if r[error_key] == "" else r[error_key] for r in rows], dtype=float)
    vis = np.array([r["visible_fraction"] for r in rows], dtype=float)
    fig, ax = plt.subplots(figsize=(7, 3.2))
    ax.plot(t, err * 1e3, lw=1.2, label=error_label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("error [mm]")
    ax2 = ax.twinx()
    ax2.fill_between(t, 0, 1 - vis, color="0.6", alpha=0.3, step="mid", label="hidden joints (share)")
    ax2.set_ylim(0, 1)
    ax2.set_ylabel("hidden share")
    ax.set_title(f"{metrics.get('scenario', '')} · seed {metrics.get('seed', '')} · {metrics.get('predictor', '')}")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    paths = [out_dir / "error_over_time.png"]
    _save(fig, paths[0])
    plt.close(fig)
    forecast = {int(h): v for h, v in metrics.get("forecast_mm", {}).items() if v is not None}
    if forecast:
        fig, ax = plt.subplots(figsize=(4.5, 3.2))
        ax.plot(list(forecast), list(forecast.values()), "o-")
        ax.set_xlabel("horizon [ms]")
        ax.set_ylabel("MPJPE [mm]")
        ax.set_title("open-loop forecast error")
        fig.tight_layout()
        paths.append(out_dir / "error_vs_horizon.png")
        _save(fig, paths[-1])
        plt.close(fig)
    return paths


def plot_sweep(path: str | Path, summary: Sequence[dict], x_key: str, series_key: str | None,
               y_keys: Sequence[str]) -> Path:
    """One panel per metric in ``y_keys``: mean against ``x_key``, one line per ``series_key`` value."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(y_keys), figsize=(4.2 * len(y_keys), 3.4), squeeze=False)
    series = sorted({str(r.get(series_key, "")) for r in summary}) if series_key else [""]
    for ax, y_key in zip(axes[0], y_keys):
        for name in series:
            pts = sorted((float(r[x_key]), r[y_key]) for r in summary
                         if (not series_key or str(r.get(series_key)) == name) and r.get(y_key) not in (None, ""))
            if pts:
                ax.plot(*zip(*pts), "o-", label=name or None)
        ax.set_xlabel(x_key)
        ax.set_ylabel(y_key)
        ax.grid(alpha=0.3)
    if series_key:
        axes[0][0].legend(fontsize=8, title=series_key, title_fontsize=8)
    fig.tight_layout()
    _save(fig, Path(path))
    plt.close(fig)
    return Path(path)


class VideoWriter:
    """MP4 from MuJoCo's offscreen renderer: the scene (human, robot) plus the prediction as a ghost.

    The ghost is drawn as spheres added to the rendered scene only (the model is untouched): the
    reconstruction of now in green, the forecast frame the task acts on in translucent red. With
    ``views`` (the perception's :class:`sim.occlusion.Camera` s), each frame also shows, side by side, what
    each camera sees from its pose and vertical field of view, the true joints it saw drawn green and the
    ones it did not see red. Needs an OpenGL context without a screen: ``MUJOCO_GL=egl`` (set here if
    unset) or ``osmesa``.
    """

    def __init__(self, path: str | Path, model, *, fps: float, camera: str = "overview", width: int = 640,
                 height: int = 480, views=()) -> None:
        os.environ.setdefault("MUJOCO_GL", "egl")
        import imageio.v2 as imageio
        import mujoco

        self._mujoco = mujoco
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(f".{self.path.stem}.tmp.mp4")
        self.model = model
        self.renderer = mujoco.Renderer(model, height, width)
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
                  truth: np.ndarray | None = None, seen_by: dict | None = None) -> None:
        self.renderer.update_scene(data, camera=self.camera)
        for points, rgba in ((now, (0.2, 0.9, 0.3, 0.9)), (ahead, (0.95, 0.2, 0.2, 0.45))):
            if points is not None:
                for p in points:
                    if np.isfinite(p).all():
                        self._sphere(p, rgba, 0.025)
        frames = [self.renderer.render()]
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
