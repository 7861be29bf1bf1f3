"""Animation of a twin replay: MuJoCo offscreen rendering to a GIF, where the machine can render.

MuJoCo picks its OpenGL backend when it is imported (``MUJOCO_GL``), so the frames are rendered in a
child process (``python -m cauto_opt.study.twin_render``) with ``MUJOCO_GL=egl``, then ``osmesa``.
The child steps the twin with the replay's servo set points (zero-order hold, servo slew, as
:func:`cauto_opt.twin.replay.replay`) in a plain ``mj_step`` loop and renders every
``1 / FPS`` s. Where neither backend works the result says so and why; nothing fails.

The frames (:data:`WIDTH` x :data:`HEIGHT`, the twin's offscreen buffer) show the twin on a light
background over a floor grid, the carried mass joined to the top disk by a rod (its body sits at
``carried_com_m`` above the disk), and the simulated time at the bottom. These are drawn by a copy of
the twin's model with only visual elements added (sky, floor, rod: massless, no contacts), posed at
each frame from the twin's own state: the dynamics are the twin's.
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

__all__ = ["BACKENDS", "render_replay_gif", "scene_xml", "stamp_box"]

BACKENDS = ("egl", "osmesa")
FPS = 10.0
#: Frame size [px]: the twin's offscreen buffer (``<visual><global offwidth offheight>``).
WIDTH, HEIGHT = 640, 480
#: Radius of the carried mass's sphere in the twin's MJCF [m] (:func:`cauto_opt.twin.mjcf.build_mjcf`).
_PAYLOAD_RADIUS_M = 0.03
#: Colours of the GIF's palette (fewer: smaller file).
COLOURS = 48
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


def scene_xml(xml: str, design: Any) -> str:
    """The twin's MJCF with visual elements only: a light gradient sky, a floor grid just below the
    base, and a rod from the top disk to the carried mass (massless, no contacts; the bodies, joints
    and their order are unchanged, so the twin's ``qpos`` poses it)."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(xml)
    asset = root.find("asset")
    if asset is None:
        asset = ET.SubElement(root, "asset")
    ET.SubElement(asset, "texture", name="render_sky", type="skybox", builtin="gradient", rgb1="0.97 0.97 0.99",
                  rgb2="0.82 0.86 0.92", width="64", height="64")  # fmt: skip
    ET.SubElement(asset, "texture", name="render_grid", type="2d", builtin="checker", rgb1="0.93 0.93 0.93",
                  rgb2="0.88 0.89 0.9", width="64", height="64", mark="edge", markrgb="0.7 0.7 0.74")  # fmt: skip
    ET.SubElement(asset, "material", name="render_floor", texture="render_grid", texrepeat="8 8", reflectance="0")
    vis = root.find("visual")
    if vis is None:
        vis = ET.SubElement(root, "visual")
    ET.SubElement(vis, "headlight", ambient="0.45 0.45 0.45", diffuse="0.5 0.5 0.5")
    world = root.find("worldbody")
    size = 2.5 * float(design.tendon_length_max_m)
    ET.SubElement(world, "geom", name="render_floor", type="plane", pos=f"0 0 {-0.01:g}", size=f"{size:g} {size:g} 0.01",
                  material="render_floor", contype="0", conaffinity="0", mass="0")  # fmt: skip
    carried = root.find(".//body[@name='carried']")
    if carried is not None:
        c = [float(v) for v in carried.get("pos", "0 0 0").split()]
        if any(abs(v) > 1e-9 for v in c):
            ET.SubElement(carried, "geom", name="render_rod", type="capsule", size="0.004",
                          fromto=f"0 0 0 {-c[0]:g} {-c[1]:g} {-c[2]:g}", rgba="0.25 0.3 0.4 1",
                          contype="0", conaffinity="0", mass="0")  # fmt: skip
        for g in carried.findall("geom"):
            if g.get("name") == "carried_geom":
                g.attrib.pop("material", None)
                g.set("rgba", "0.3 0.5 0.8 1")
    return ET.tostring(root, encoding="unicode")


def _font() -> Any:
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=18)
    except TypeError:  # Pillow < 10.1: the bitmap font
        return ImageFont.load_default()


def stamp_box(width: int, height: int) -> tuple[int, int, int, int]:
    """The time stamp's box (left, top, right, bottom) [px], bottom centre of a frame: below the
    torso, so that the frames change in one column only (a smaller GIF)."""
    from PIL import Image, ImageDraw

    w = ImageDraw.Draw(Image.new("RGB", (1, 1))).textlength("t = 00.00 s  (commands stopped)", font=_font())
    x = int(round((width - w) / 2))
    return x - 6, height - 34, x + int(math.ceil(w)) + 6, height - 6


def _stamp(img: Any, t_s: float, stop_s: float) -> Any:
    """``img`` with the simulated time (and whether the commands still run) in :func:`stamp_box`."""
    from PIL import ImageDraw

    draw = ImageDraw.Draw(img)
    box = stamp_box(img.width, img.height)
    text = f"t = {t_s:5.2f} s" + ("" if t_s <= stop_s else "  (commands stopped)")
    draw.rectangle(box, fill=(255, 255, 255), outline=(170, 170, 170))
    draw.text((box[0] + 6, box[1] + 4), text, fill=(20, 20, 20), font=_font())
    return img


#: Colours of the time stamp (text, box), always in the palette.
_STAMP_COLOURS = ((20, 20, 20), (255, 255, 255), (170, 170, 170))


def _palette(img: Any) -> Any:
    """A palette image of :data:`COLOURS` colours: those of ``img`` (median cut) and the stamp's."""
    from PIL import Image

    n = COLOURS - len(_STAMP_COLOURS)
    rgb = img.quantize(colors=n, method=Image.Quantize.MEDIANCUT).getpalette()[: 3 * n]
    rgb += [c for col in _STAMP_COLOURS for c in col]
    rgb += rgb[-3:] * (256 - len(rgb) // 3)  # pad with a used colour (not black)
    pal = Image.new("P", (1, 1))
    pal.putpalette(rgb)
    return pal


def _render(directory: Path) -> dict[str, Any]:  # runs in the child process
    import mujoco
    from PIL import Image

    from cauto_opt.model.design import design_from_dict
    from cauto_opt.twin.engine import Twin
    from cauto_opt.twin.mjcf import compile_model, twin_spec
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
    vm = compile_model(scene_xml(twin.xml, design))  # what is drawn; the twin's model steps
    vd = mujoco.MjData(vm)
    if vm.nq != m.nq:
        raise RuntimeError(f"render model has {vm.nq} coordinates, the twin {m.nq}")
    vm.vis.quality.offsamples = 0  # software OpenGL (llvmpipe) here: no multisampling, shadows or reflections
    vm.vis.quality.shadowsize = 0
    renderer = mujoco.Renderer(vm, HEIGHT, WIDTH)
    cam = mujoco.MjvCamera()
    top = float(design.tendon_length_max_m) + max(0.0, float(design.carried_com_m[2])) + _PAYLOAD_RADIUS_M
    cam.lookat[:] = (0.0, 0.0, 0.5 * top)  # the whole torso and the carried mass in view
    cam.distance = 1.6 * top
    cam.azimuth, cam.elevation = 135.0, -15.0
    stop_s = float(t_cmd[-1])
    frames = []
    palette = None
    for s in range(n_steps + 1):
        if s % every == 0:
            vd.qpos[:] = d.qpos
            mujoco.mj_forward(vm, vd)
            renderer.update_scene(vd, camera=cam)
            for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION):
                renderer.scene.flags[flag] = False
            img = _stamp(Image.fromarray(renderer.render()), s * dt, stop_s)
            if palette is None:  # one palette for every frame: what does not move stays the same pixels,
                palette = _palette(img)  # and the GIF stores only the changes
            frames.append(img.quantize(palette=palette, dither=Image.Dither.NONE))
        if s < n_steps:
            d.ctrl[:] = step_ctrl[s]
            mujoco.mj_step(m, d)
    renderer.close()
    frames[0].save(directory / "replay.gif", save_all=True, append_images=frames[1:], duration=int(1000 / FPS), loop=0, optimize=True)
    return {"frames": len(frames), "fps": FPS, "simulated_s": n_steps * dt, "size_px": [WIDTH, HEIGHT],
            "bytes": (directory / "replay.gif").stat().st_size}  # fmt: skip


if __name__ == "__main__":
    print(json.dumps(_render(Path(sys.argv[1]))))
