"""Build the MuJoCo model of the garment pick-and-place scene.

The static scene and the robot are MJCF files in ``dpl_aug_env/assets``; the garment is a
``flexcomp`` cloth added here so that its resolution and material can be configured.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

ASSETS_DIR = Path(__file__).resolve().parent.parent / "assets"
SCENE_FILE = ASSETS_DIR / "scene.xml"
ROBOT_FILE = ASSETS_DIR / "robot.xml"

DRUM_AXIS_Y = -0.22
"""Drum axis, y coordinate [m] (the axis runs along x)."""
DRUM_AXIS_Z = 0.75
"""Drum axis, z coordinate [m]."""
DRUM_RADIUS = 0.21
"""Inner radius of the drum [m]."""
DRUM_X_RANGE = (0.40, 0.76)
"""Front and back of the drum along x [m]."""
DOOR_RADIUS = 0.18
"""Radius of the round opening in the washing machine's front panel [m]."""
BASKET_CENTRE = (0.13, -0.62, 0.39)
"""Centre of the basket's inner floor [m]."""
BASKET_INNER_HALF_SIZE = (0.22, 0.18, 0.09)
"""Half extents of the basket's inner volume along x, y, z [m]."""


@dataclass(frozen=True)
class GarmentConfig:
    """The garment: a square ``flexcomp`` cloth held together by edge-length constraints.

    Attributes
    ----------
    resolution : int
        Vertices per side (the cloth has ``resolution**2`` vertices); at least 4.
    size : float
        Side length of the flat garment [m].
    mass : float
        Total mass [kg].
    radius : float
        Contact radius of the vertices and the cloth's half thickness [m].
    friction : float
        Sliding friction coefficient of the cloth. A contact takes the larger of the two
        geoms' coefficients, so the gripper pads (1.2) grip and the rest of the robot (0.3) and
        the steel drum (0.35) let it slide.
    edge_damping : float
        Damping of the edge-length constraints [N s/m].
    """

    resolution: int = 9
    size: float = 0.22
    mass: float = 0.12
    radius: float = 0.0065
    friction: float = 0.3
    edge_damping: float = 0.002

    def __post_init__(self) -> None:
        if not isinstance(self.resolution, int) or self.resolution < 4:
            raise ValueError(f"garment resolution must be an int >= 4, got {self.resolution!r}")
        for name in ("size", "mass", "radius", "friction"):
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"garment {name} must be > 0, got {value!r}")
        if self.edge_damping < 0:
            raise ValueError(f"garment edge_damping must be >= 0, got {self.edge_damping!r}")
        if self.radius * 4 > self.spacing:
            raise ValueError(
                f"garment radius {self.radius} m is too large for a vertex spacing of "
                f"{self.spacing:.4f} m (needs radius <= spacing / 4)"
            )

    @property
    def spacing(self) -> float:
        """Distance between neighbouring vertices of the flat cloth [m]."""
        return self.size / (self.resolution - 1)

    @property
    def n_vertices(self) -> int:
        """Number of vertices of the cloth."""
        return self.resolution**2


GARMENT_SPAWN_POS = (0.58, DRUM_AXIS_Y, 0.72)
"""Where the flat garment is compiled [m]; every reset moves it from here into the drum."""


def drum_floor_height(y: np.ndarray | float) -> np.ndarray | float:
    """Height [m] of the drum's inner floor under lateral positions ``y`` [m].

    The drum's axis runs along x; ``y`` is held within 20 cm of the axis (1 cm inside the wall).
    """
    lateral = np.clip(np.asarray(y) - DRUM_AXIS_Y, -0.2, 0.2)
    return DRUM_AXIS_Z - np.sqrt(DRUM_RADIUS**2 - lateral**2)


def scene_xml(
    garment: GarmentConfig,
    timestep: float,
    framebuffer: tuple[int, int] = (480, 640),
    extra_geoms: Sequence[Mapping[str, str]] = (),
) -> str:
    """Return the MJCF text of the whole scene with the garment.

    Parameters
    ----------
    garment : GarmentConfig
        The cloth to add.
    timestep : float
        Physics timestep [s].
    framebuffer : tuple of int
        Smallest offscreen framebuffer (height, width) [px] the renderers need.
    extra_geoms : sequence of mapping
        MJCF attributes of static ``<geom>`` elements added to the world body before the
        garment (e.g. the rail of :mod:`dpl_aug_env.envs.reach_grasp`); none by default, which
        leaves the scene exactly as in ``scene.xml``.

    Returns
    -------
    str
        MJCF that includes ``robot.xml``; compile it with :func:`build_model`.
    """
    root = ET.fromstring(SCENE_FILE.read_text())
    option = root.find("option")
    assert option is not None
    option.set("timestep", repr(float(timestep)))
    offscreen = root.find("visual/global")
    assert offscreen is not None
    offscreen.set("offheight", str(max(480, framebuffer[0])))
    offscreen.set("offwidth", str(max(640, framebuffer[1])))
    worldbody = root.find("worldbody")
    assert worldbody is not None
    for attributes in extra_geoms:
        ET.SubElement(worldbody, "geom", dict(attributes))
    spacing = f"{garment.spacing:.6f}"
    flex = ET.SubElement(
        worldbody,
        "flexcomp",
        {
            "name": "garment",
            "type": "grid",
            "dim": "2",
            "count": f"{garment.resolution} {garment.resolution} 1",
            "spacing": f"{spacing} {spacing} {spacing}",
            "pos": " ".join(f"{v:.4f}" for v in GARMENT_SPAWN_POS),
            "radius": repr(garment.radius),
            "mass": repr(garment.mass),
            "rgba": "0.85 0.30 0.35 1",
        },
    )
    ET.SubElement(flex, "edge", {"equality": "true", "damping": repr(garment.edge_damping)})
    ET.SubElement(
        flex,
        "contact",
        {
            "condim": "3",
            "friction": f"{garment.friction} 0.005 0.0001",
            "selfcollide": "none",
            "contype": "4",
            "conaffinity": "3",
            "solref": "0.003 1",
        },
    )
    return ET.tostring(root, encoding="unicode")


def subtree_geoms(model: mujoco.MjModel, body_name: str) -> np.ndarray:
    """Geom ids of a body and its descendants (empty if the model has no such body)."""
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body_name)
    if root < 0:
        return np.zeros(0, dtype=int)
    inside = np.zeros(model.nbody, dtype=bool)
    for body in range(model.nbody):  # parents come before their children
        inside[body] = body == root or (body > 0 and inside[model.body_parentid[body]])
    return np.flatnonzero(inside[model.geom_bodyid])


def build_model(
    garment: GarmentConfig | None = None,
    timestep: float = 0.0025,
    framebuffer: tuple[int, int] = (480, 640),
    extra_geoms: Sequence[Mapping[str, str]] = (),
) -> mujoco.MjModel:
    """Compile the scene with the given garment.

    Parameters
    ----------
    garment : GarmentConfig, optional
        The cloth; the default is a 9 x 9 garment.
    timestep : float
        Physics timestep [s].
    framebuffer : tuple of int
        Smallest offscreen framebuffer (height, width) [px].
    extra_geoms : sequence of mapping
        Static geoms to add; see :func:`scene_xml`.

    Returns
    -------
    mujoco.MjModel
        The compiled model.
    """
    garment = garment or GarmentConfig()
    assets = {ROBOT_FILE.name: ROBOT_FILE.read_bytes()}
    xml = scene_xml(garment, timestep, framebuffer, extra_geoms)
    return mujoco.MjModel.from_xml_string(xml, assets=assets)
