"""Animation of a twin replay: MuJoCo offscreen rendering to a small GIF, where the machine can render.

MuJoCo picks its OpenGL backend when it is imported (``MUJOCO_GL``), so the frames are rendered in a
child process (``python -m cauto_opt.study.twin_render``) with ``MUJOCO_GL=egl``, then ``osmesa``.
The child steps the twin with the replay's servo set points (zero-order hold, servo slew, as
:func:`cauto_opt.twin.replay.replay`) in a plain ``mj_step`` loop and renders every
``1 / FPS`` s. Where neither backend works the result says so and why; nothing fails.
"""

from __future__ import annotations

import base64
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["BACKENDS", "render_replay_gif"]

BACKENDS = ("egl", "osmesa")
FPS = 10.0
WIDTH, HEIGHT = 320, 260
SETTLE_S = 1.0
_TIMEOUT_S = 90.0


def render_replay_gif(design: Any, commands: Any) -> dict[str, Any]:
    """Render the replay of ``commands`` as a GIF: ``rendered``, ``gif_base64``, ``backend``, ``note``."""
    from cauto_opt.model.design import design_to_dict

    notes = []
    with tempfile.TemporaryDirectory(prefix="cauto-render-") as tmp:
        d = Path(tmp)
        (d / "design.json").write_text(json.dumps(design_to_dict(design)))
        np.savez(d / "commands.npz", time_s=commands.time_s, angles_rad=commands.angles_rad)
        for backend in BACKENDS:
            env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
            try:
                p = subprocess.run([sys.executable, "-m", "cauto_opt.study.twin_render", str(d)], env=env,
                                   capture_output=True, text=True, timeout=_TIMEOUT_S)  # fmt: skip
            except subprocess.TimeoutExpired:
                notes.append(f"{backend}: timed out after {_TIMEOUT_S:g} s")
                continue
            gif = d / "replay.gif"
            if p.returncode == 0 and gif.is_file():
                info = json.loads(p.stdout.strip().splitlines()[-1])
                return {"rendered": True, "backend": backend, "gif_base64": base64.b64encode(gif.read_bytes()).decode("ascii"),
                        "note": f"MuJoCo offscreen rendering with MUJOCO_GL={backend}", **info}  # fmt: skip
            last = (p.stderr.strip().splitlines() or ["no output"])[-1]
            notes.append(f"{backend}: {last[:200]}")
    return {"rendered": False, "backend": None, "gif_base64": None,
            "note": "not rendered on this machine (MuJoCo offscreen rendering failed: " + "; ".join(notes) + ")"}  # fmt: skip


def _render(directory: Path) -> dict[str, Any]:  # runs in the child process
    import mujoco
    from PIL import Image

    from cauto_opt.model.design import design_from_dict
    from cauto_opt.twin.engine import Twin
    from cauto_opt.twin.mjcf import twin_spec
    from cauto_opt.twin.replay import slew_limited, start_at_rest

    design = design_from_dict(json.loads((directory / "design.json").read_text()))
    cmd = np.load(directory / "commands.npz")
    t_cmd, ang = cmd["time_s"], cmd["angles_rad"]
    twin = Twin(design, twin_spec(design))
    m, d = twin.model, twin.data
    ctrl_all, _ = start_at_rest(design, twin, ang)
    dt = float(m.opt.timestep)
    n_steps = int(math.floor((float(t_cmd[-1]) + SETTLE_S) / dt + 1e-9))
    step_cmd = np.searchsorted(t_cmd, np.arange(n_steps) * dt + 1e-9, side="right") - 1
    step_ctrl = slew_limited(ctrl_all[step_cmd], ctrl_all[0], design.servo_max_velocity_rad_s * design.spool_radius_m * dt)
    every = max(1, int(round(1.0 / (FPS * dt))))
    m.vis.quality.offsamples = 0  # software OpenGL (llvmpipe) here: no multisampling, shadows or reflections
    m.vis.quality.shadowsize = 0
    renderer = mujoco.Renderer(m, HEIGHT, WIDTH)
    for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_SKYBOX):
        renderer.scene.flags[flag] = False
    cam = mujoco.MjvCamera()
    cam.lookat[:] = (0.0, 0.0, 0.75 * design.tendon_length_max_m)
    cam.distance = 3.3 * design.tendon_length_max_m
    cam.azimuth, cam.elevation = 135.0, -12.0
    frames = []
    for s in range(n_steps + 1):
        if s % every == 0:
            renderer.update_scene(d, camera=cam)
            for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_SKYBOX):
                renderer.scene.flags[flag] = False
            frames.append(Image.fromarray(renderer.render()).convert("P", palette=Image.Palette.ADAPTIVE, colors=64))
        if s < n_steps:
            d.ctrl[:] = step_ctrl[s]
            mujoco.mj_step(m, d)
    renderer.close()
    frames[0].save(directory / "replay.gif", save_all=True, append_images=frames[1:], duration=int(1000 / FPS), loop=0, optimize=True)
    return {"frames": len(frames), "fps": FPS, "simulated_s": n_steps * dt, "size_px": [WIDTH, HEIGHT]}


if __name__ == "__main__":
    print(json.dumps(_render(Path(sys.argv[1]))))
