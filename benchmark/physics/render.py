"""Offscreen rendering of physical kitchens: an overview, an agent's egocentric head camera, and a
gallery of many kitchens.

MuJoCo picks its OpenGL backend when it is first imported (``MUJOCO_GL``), so rendering runs in a
child process started with a backend that works here: ``MUJOCO_GL`` if you set it (egl, osmesa or
glfw), else the first of EGL and OSMesa that passes a probe. `find_gl_backend` does the probing;
`render_to_file` / `gallery_to_file` run ``python -m benchmark.physics.render`` in that child.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

CANDIDATES = ("egl", "osmesa")
CAMERAS = ("overview", "helper", "main")
WALL_GROUP = 1  # the arena puts the room walls in this geom group
_PROBE = (
    "import mujoco\n"
    'm = mujoco.MjModel.from_xml_string(\'<mujoco><worldbody><geom size=".1"/></worldbody>'
    "</mujoco>')\n"
    "r = mujoco.Renderer(m, 8, 8); d = mujoco.MjData(m); mujoco.mj_forward(m, d)\n"
    "r.update_scene(d); r.render()\n"
)


class NoGLBackend(RuntimeError):
    """No OpenGL backend for offscreen rendering works on this machine."""


def find_gl_backend() -> str:
    """The MuJoCo GL backend to render with (probed in child processes)."""
    given = os.environ.get("MUJOCO_GL", "").strip().lower()
    tried = [given] if given in ("egl", "osmesa", "glfw") else list(CANDIDATES)
    for gl in tried:
        env = {**os.environ, "MUJOCO_GL": gl}
        r = subprocess.run(
            [sys.executable, "-c", _PROBE], env=env, capture_output=True, timeout=120
        )
        if r.returncode == 0:
            return gl
    raise NoGLBackend(
        f"no OpenGL backend for offscreen rendering (tried MUJOCO_GL={', '.join(tried)}): install "
        "EGL (libegl1 + a driver, e.g. libegl-mesa0) or OSMesa (apt-get install libosmesa6)"
    )


def _run_child(args: list[str]) -> None:
    gl = find_gl_backend()
    env = {**os.environ, "MUJOCO_GL": gl}
    r = subprocess.run([sys.executable, "-m", "benchmark.physics.render", *args], env=env,
                       capture_output=True, text=True)  # fmt: skip
    if r.returncode != 0:
        last = (r.stderr.strip().splitlines() or ["unknown error"])[-1]
        raise RuntimeError(f"rendering failed ({gl}): {last}")


def render_to_file(kitchen: int, out: str | Path, camera: str = "overview", width: int = 960,
                   height: int = 720) -> Path:  # fmt: skip
    """Render one kitchen to a PNG (in a child process with a working GL backend)."""
    if camera not in CAMERAS:
        raise ValueError(f"unknown camera {camera!r}; choose from {', '.join(CAMERAS)}")
    _run_child(["--kitchen", str(kitchen), "--out", str(out), "--camera", camera,
                "--width", str(width), "--height", str(height)])  # fmt: skip
    return Path(out)


def gallery_to_file(kitchens: Sequence[int], out: str | Path, cols: int = 6, tile=(320, 240)):
    """A grid of overview renders of many kitchens, labelled with their ids."""
    _run_child(["--gallery", ",".join(map(str, kitchens)), "--out", str(out), "--cols", str(cols),
                "--width", str(tile[0]), "--height", str(tile[1])])  # fmt: skip
    return Path(out)


# --------------------------------------------------------------------------- in the child process


def _scene_for(kitchen_id: int):
    import types

    from benchmark.kitchens import load_kitchen
    from benchmark.physics.arena import build_scene
    from benchmark.physics.env import place_episode
    from benchmark.physics.planner import Planner
    from benchmark.world.episodes import make_episode

    kitchen = load_kitchen(kitchen_id)
    scene = build_scene(kitchen)
    ep = make_episode(kitchen, "ArrangeRoom", "full", seed=0)
    fields = {k: np.asarray(getattr(ep, k)) for k in ("capability", "init_open", "init_on",
              "init_parent", "init_spot", "agent_cell", "agent_yaw")}  # fmt: skip
    epn = types.SimpleNamespace(entity_type=np.asarray(kitchen.entity_type), **fields)
    place_episode(scene, Planner(scene), epn)
    return scene


def render_array(kitchen_id: int, camera: str = "overview", width: int = 960, height: int = 720):
    """RGB array of a kitchen (objects placed as in ArrangeRoom seed 0). Needs MUJOCO_GL set."""
    import mujoco

    scene = _scene_for(kitchen_id)
    m, d = scene.model, scene.data
    m.vis.global_.offwidth = max(m.vis.global_.offwidth, width)
    m.vis.global_.offheight = max(m.vis.global_.offheight, height)
    renderer = mujoco.Renderer(m, height, width)
    if camera == "overview":
        cam = mujoco.MjvCamera()
        sx, sy = (float(v) for v in scene.kitchen.room_size)
        cam.lookat[:] = [sx / 2, sy / 2, 0.6]
        cam.distance = 1.5 * max(sx, sy) + 1.2
        cam.elevation = -62.0
        cam.azimuth = 60.0
        option = mujoco.MjvOption()
        option.geomgroup[WALL_GROUP] = 0  # see in from above
        renderer.update_scene(d, camera=cam, scene_option=option)
    else:
        renderer.update_scene(d, camera=f"{camera}/head_camera")
    pixels = renderer.render().copy()
    renderer.close()
    return pixels


def _save_png(pixels: np.ndarray, out: str | Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image

    Path(out).parent.mkdir(parents=True, exist_ok=True)
    matplotlib.image.imsave(str(out), pixels)


def _gallery(ids: list[int], cols: int, width: int, height: int) -> np.ndarray:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = -(-len(ids) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(cols * width / 100, rows * (height + 24) / 100),
                             dpi=100, squeeze=False)  # fmt: skip
    for ax in axes.ravel():
        ax.axis("off")
    for ax, kid in zip(axes.ravel(), ids, strict=False):
        ax.imshow(render_array(kid, "overview", width, height))
        split = "train" if kid < 20 else ("test" if kid < 30 else "extra")
        ax.set_title(f"kitchen {kid} ({split})", fontsize=9)
    fig.tight_layout(pad=0.3)
    fig.canvas.draw()
    pixels = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return pixels


def _main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="render kitchens offscreen (needs MUJOCO_GL set)")
    p.add_argument("--kitchen", type=int)
    p.add_argument("--gallery", type=str, help="comma-separated kitchen ids")
    p.add_argument("--out", required=True)
    p.add_argument("--camera", default="overview", choices=CAMERAS)
    p.add_argument("--width", type=int, default=960)
    p.add_argument("--height", type=int, default=720)
    p.add_argument("--cols", type=int, default=6)
    a = p.parse_args(argv)
    if a.gallery:
        pixels = _gallery([int(x) for x in a.gallery.split(",")], a.cols, a.width, a.height)
    else:
        pixels = render_array(a.kitchen, a.camera, a.width, a.height)
    _save_png(pixels, a.out)


if __name__ == "__main__":
    _main()
