"""The SARAS scene per target-plate orientation: its MJCF and its cached render scene.

The plate's squares are static geoms, baked into the renderer's background, so
each of the ``sims.saras_layout.N_ORIENT`` orientations is its own MJCF and its
own :class:`sims._render_scene.RenderScene` (one renderer compile each).
"""

from __future__ import annotations

import functools

import mujoco

from sims import saras_layout as S
from sims import scene
from sims._render_scene import build_scene

__all__ = ["model_xml", "render_scene"]


def model_xml(orient: int = 0) -> str:
    """The SARAS MJCF with the target plate at orientation ``orient``."""
    xml = scene.build_xml("saras")
    if orient == 0:
        return xml
    return xml.replace(S.extra_geoms_xml(0), S.extra_geoms_xml(orient))


@functools.cache
def render_scene(orient: int = 0):
    """The cached :class:`sims._render_scene.RenderScene` of orientation ``orient``."""
    if not 0 <= int(orient) < S.N_ORIENT:
        raise ValueError(f"orientation {orient} out of range 0..{S.N_ORIENT - 1}")
    return build_scene(mujoco.MjModel.from_xml_string(model_xml(int(orient))), "saras")
