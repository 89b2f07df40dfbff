"""One world (drone, its trunks, the person) as MJCF, for MuJoCo's viewer and renderer.

``python -m mujoco.viewer --mjcf world.xml`` opens the file.  The trunks are
static geoms here only: the training worlds keep them as arrays (see
``forest``).  The person is a mocap body, so a renderer can move a walking
one; with a flown ``path`` the file also marks it with small ghost spheres
and holds one keyframe per step (the viewer's keyframe slider replays it).
``python -m sourceseek_jax.render --run runs/NAME --viewer world.xml``
writes such a file for a trained run.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from sourceseek_jax.env import EnvState
from sourceseek_jax.files import write_atomic

#: Steps between two ghost spheres of a flown path.
_GHOST_EVERY = 2


def world_mjcf(state: EnvState, scene_path: str | os.PathLike, path: dict | None = None) -> str:
    """MJCF text of one (unbatched) world state, drone placed where it is.

    Args:
      state: the world (its drone, forest, source and arena: the ground is
        drawn as wide as its arena, and a little more).
      scene_path: the drone's MJCF scene.
      path: optionally a flown episode of this world: ``positions`` (T, 3),
        ``attitude`` (T, 4) and ``source`` (T, 3), NaN rows after its end
        (``heldout.rollout(..., record_path=True)`` for one world).  Adds
        ghost spheres along the path and one keyframe per step.
    """
    root = ET.parse(scene_path).getroot()
    asset = root.find("asset")
    if asset is None:
        asset = ET.SubElement(root, "asset")
    ET.SubElement(asset, "material", name="bark", rgba=".45 .3 .18 1")
    ET.SubElement(asset, "material", name="person", rgba="1 .2 .1 1")
    ET.SubElement(asset, "material", name="ghost", rgba=".2 .6 1 .5")
    ET.SubElement(
        asset,
        "texture",
        name="sky",
        type="skybox",
        builtin="gradient",
        rgb1=".55 .7 .9",
        rgb2=".9 .93 1",
        width="128",
        height="128",
    )
    world = root.find("worldbody")
    ground = world.find("geom[@name='ground']")
    if ground is not None:
        half = float(state.conditions.arena_size_m) / 2 + 10
        ground.set("size", f"{half:g} {half:g} 0.1")
    drone = world.find("body")
    qpos = np.asarray(state.data.qpos)
    drone.set("pos", " ".join(f"{v:.4f}" for v in qpos[:3]))
    drone.set("quat", " ".join(f"{v:.5f}" for v in qpos[3:7]))
    # Arms and rotors for the eye; the training scene leaves them out for speed.
    for sign in (1, -1):
        ET.SubElement(
            drone,
            "geom",
            type="capsule",
            size="0.01",
            material="frame",
            fromto=f"-0.125 {-0.125 * sign} 0 0.125 {0.125 * sign} 0",
        )
    for x, y in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        ET.SubElement(
            drone, "geom", type="cylinder", size="0.06 0.005", material="rotor", pos=f"{0.125 * x} {0.125 * y} 0.02"
        )
    forest = state.forest
    for i, (xy, r, h, on) in enumerate(
        zip(
            np.asarray(forest.xy),
            np.asarray(forest.radius),
            np.asarray(forest.height),
            np.asarray(forest.active),
            strict=True,
        )
    ):
        if on:
            ET.SubElement(
                world,
                "geom",
                name=f"trunk_{i}",
                type="cylinder",
                material="bark",
                size=f"{r:.3f} {h / 2:.3f}",
                pos=f"{xy[0]:.3f} {xy[1]:.3f} {h / 2:.3f}",
            )
    src = np.asarray(state.source_pos)
    person = ET.SubElement(world, "body", name="person", mocap="true", pos=f"{src[0]:.3f} {src[1]:.3f} 0")
    ET.SubElement(
        person,
        "geom",
        name="source",
        type="capsule",
        material="person",
        size="0.2",
        fromto=f"0 0 0.2 0 0 {max(src[2], 0.2) + 0.6:.3f}",
    )
    if path is not None:
        _add_path(root, world, path)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode")


def _add_path(root: ET.Element, world: ET.Element, path: dict) -> None:
    """Ghost spheres along the flown path and a keyframe (drone pose, person position) per step."""
    positions = np.asarray(path["positions"])
    flown = positions[np.all(np.isfinite(positions), axis=-1)]
    for t in range(0, len(flown), _GHOST_EVERY):
        x, y, z = flown[t]
        ET.SubElement(
            world,
            "geom",
            name=f"ghost_{t}",
            type="sphere",
            size="0.06",
            material="ghost",
            pos=f"{x:.3f} {y:.3f} {z:.3f}",
        )
    keyframes = ET.SubElement(root, "keyframe")
    attitude, source = np.asarray(path["attitude"]), np.asarray(path["source"])
    for t in range(len(flown)):
        qpos = np.concatenate([flown[t], attitude[t]])
        ET.SubElement(
            keyframes,
            "key",
            name=f"step_{t}",
            qpos=" ".join(f"{v:.5f}" for v in qpos),
            mpos=f"{source[t, 0]:.4f} {source[t, 1]:.4f} 0",
        )


def write_world_mjcf(
    state: EnvState,
    scene_path: str | os.PathLike,
    out_path: str | os.PathLike,
    path: dict | None = None,
) -> Path:
    """Writes ``world_mjcf`` to ``out_path`` atomically and returns the path."""
    return write_atomic(out_path, world_mjcf(state, scene_path, path))
