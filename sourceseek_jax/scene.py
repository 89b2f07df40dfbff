"""Writes one world (drone, its trunks, the source) as MJCF for MuJoCo's viewer.

``python -m mujoco.viewer --mjcf world.xml`` opens the file.  The trunks and
the source are static geoms here only: the training worlds keep them as
arrays (see ``forest``).
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from sourceseek_jax.env import EnvState
from sourceseek_jax.files import write_atomic


def world_mjcf(state: EnvState, scene_path: str | os.PathLike) -> str:
    """MJCF text of one (unbatched) world state, drone placed where it is."""
    root = ET.parse(scene_path).getroot()
    asset = root.find("asset")
    if asset is None:
        asset = ET.SubElement(root, "asset")
    ET.SubElement(asset, "material", name="bark", rgba=".45 .3 .18 1")
    ET.SubElement(asset, "material", name="person", rgba="1 .2 .1 1")
    world = root.find("worldbody")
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
    ET.SubElement(
        world,
        "geom",
        name="source",
        type="capsule",
        material="person",
        size="0.2",
        fromto=f"{src[0]:.3f} {src[1]:.3f} 0.2 {src[0]:.3f} {src[1]:.3f} {max(src[2], 0.2) + 0.6:.3f}",
    )
    ET.indent(root)
    return ET.tostring(root, encoding="unicode")


def write_world_mjcf(state: EnvState, scene_path: str | os.PathLike, out_path: str | os.PathLike) -> Path:
    """Writes ``world_mjcf`` to ``out_path`` atomically and returns the path."""
    return write_atomic(out_path, world_mjcf(state, scene_path))
