"""Build the co-lift scene for N arms from one arm model and one payload model (MjSpec).

Arms are spaced evenly on a ring around the payload ("ring" layout), each facing the centre. The
payload's handle template is copied to every arm's angle. Two quantities are derived, not tuned:

* the payload mass, from the arms' lift capacity: weight = (min_lifters - weight_margin) * lift_force,
  so min_lifters - 1 arms at their force limit fall short by ``1 - weight_margin`` arm-forces and
  min_lifters arms have ``weight_margin`` arm-forces to spare;
* the drum radius r_b, so that min_lifters - 1 arms cannot tip the drum over its rim either. Lifters
  pulling up at handles of radius r_h tip it when (k-1) F r_b + c F r_h > W r_b, where c is the length
  of the sum of their unit direction vectors (worst case: adjacent arms). With W = (k - m) F this needs
  r_b > c r_h / (1 - m); we keep a factor ``TIP_SAFETY`` above that.

The lift drive is asymmetric: it pulls up with up to ``lift_force`` but pushes down with at most
``press_force`` (a small fraction of it). The arm is gravity-compensated, so that is enough to move
the pad down, and an arm that is not lifting (idle, reaching, pad resting on its handle) cannot hold
the payload down with more than ``press_force``: k lifters keep ``weight_margin * lift_force -
(n_arms - k) * press_force > 0`` to spare (the env config checks it).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

# avgm_arms/assets: the MJCF ships inside the package (package data in pyproject.toml), so a wheel
# finds it wherever it is installed, as Gymnasium-Robotics and dm_control find theirs.
ASSETS = Path(__file__).resolve().parents[2] / "assets"
ARM_JOINTS = ("yaw", "lift", "reach")  # actuated joints, in actuator order
GRAVITY = 9.81
TIP_SAFETY = 2.0
MIN_DRUM_RADIUS = 0.20
RING_CLEARANCE = 0.20  # arm bases stand this far outside the drum's rim


def tip_lever(n_arms: int, lifters: int) -> float:
    """Largest |sum of unit vectors| over ``lifters`` adjacent arms of an N-arm ring (0 if none)."""
    if lifters <= 0:
        return 0.0
    angles = 2 * np.pi * np.arange(lifters) / n_arms
    return float(np.hypot(np.cos(angles).sum(), np.sin(angles).sum()))


def drum_radius(n_arms: int, min_lifters: int, weight_margin: float, handle_radius: float) -> float:
    c = tip_lever(n_arms, min_lifters - 1)
    return max(MIN_DRUM_RADIUS, TIP_SAFETY * c * handle_radius / (1.0 - weight_margin))


@dataclass(frozen=True)
class SceneSpec:
    """Geometry the controllers need, read from the assets (not from N)."""

    n_arms: int
    ring_radius: float
    drum_radius: float
    arm_angles: np.ndarray  # (N,) heading of each arm's base, radians
    payload_mass: float
    payload_weight: float
    lift_force: float  # per-arm force limit of the lift actuator, upwards, N
    press_force: float  # per-arm force limit of the lift actuator, downwards, N
    force_limits: np.ndarray  # (3,) force limits of yaw, lift, reach
    gripper_offset: float  # radial distance from turret axis to gripper at reach = 0
    turret_height: float  # gripper height above the base at lift = 0


def _yaw_quat(angle: float) -> list[float]:
    return [float(np.cos(angle / 2)), 0.0, 0.0, float(np.sin(angle / 2))]


def build_scene(
    n_arms: int, lift_force: float, min_lifters: int, weight_margin: float, timestep: float,
    press_force: float,
) -> tuple[mujoco.MjModel, SceneSpec]:
    """Compile the N-arm scene. Returns the model and the geometry the controllers use."""
    # The payload model is the root of the scene; floor and arms are added around it.
    scene = mujoco.MjSpec.from_file(str(ASSETS / "payload.xml"))
    scene.modelname = f"colift_{n_arms}arms"
    scene.option.timestep = timestep
    scene.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    scene.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    world = scene.worldbody
    world.add_light(pos=[0, 0, 2.0], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8])
    world.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1.0, 1.0, 0.05],
        rgba=[0.82, 0.84, 0.86, 1], contype=1, conaffinity=1,
    )

    angles = 2 * np.pi * np.arange(n_arms) / n_arms
    payload_weight = (min_lifters - weight_margin) * lift_force
    payload_mass = payload_weight / GRAVITY

    body = scene.body("payload")
    template = scene.geom("handle")
    r_b = drum_radius(n_arms, min_lifters, weight_margin, float(np.hypot(*template.pos[:2])))
    scene.geom("drum").size[0] = r_b
    ring_radius = r_b + RING_CLEARANCE
    for i, a in enumerate(angles):
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        xy = rot @ np.asarray(template.pos[:2])
        top = template.pos[2] + template.size[2]
        body.add_geom(
            name=f"handle_{i}", type=template.type, size=template.size, pos=[*xy, template.pos[2]],
            quat=_yaw_quat(a), rgba=template.rgba, contype=template.contype,
            conaffinity=template.conaffinity, friction=template.friction, mass=template.mass,
        )
        body.add_site(name=f"handle_{i}", pos=[*xy, top], size=[0.006, 0, 0], rgba=[0, 1, 0, 1])
    handles_mass = n_arms * template.mass
    scene.delete(template)
    scene.geom("drum").mass = payload_mass - handles_mass

    for i, a in enumerate(angles):
        arm = mujoco.MjSpec.from_file(str(ASSETS / "arm.xml"))
        arm.actuator("lift").forcerange = [-press_force, lift_force]
        frame = world.add_frame(pos=[ring_radius * np.cos(a), ring_radius * np.sin(a), 0],
                                quat=_yaw_quat(a + np.pi))
        scene.attach(arm, prefix=f"arm_{i}/", frame=frame)

    for i in range(n_arms):
        for j in ARM_JOINTS:
            scene.add_sensor(name=f"arm_{i}/{j}_force", type=mujoco.mjtSensor.mjSENS_ACTUATORFRC,
                             objtype=mujoco.mjtObj.mjOBJ_ACTUATOR, objname=f"arm_{i}/{j}")
    scene.add_sensor(name="payload_pos", type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
                     objtype=mujoco.mjtObj.mjOBJ_XBODY, objname="payload")
    scene.add_sensor(name="payload_quat", type=mujoco.mjtSensor.mjSENS_FRAMEQUAT,
                     objtype=mujoco.mjtObj.mjOBJ_XBODY, objname="payload")

    model = scene.compile()
    arm0 = mujoco.MjSpec.from_file(str(ASSETS / "arm.xml"))
    limits = np.array([arm0.actuator(j).forcerange[1] for j in ARM_JOINTS])
    limits[1] = lift_force
    spec = SceneSpec(
        n_arms=n_arms, ring_radius=ring_radius, drum_radius=r_b, arm_angles=angles, payload_mass=payload_mass,
        payload_weight=payload_weight, lift_force=lift_force, press_force=press_force, force_limits=limits,
        gripper_offset=float(arm0.body("gripper").pos[0]),
        turret_height=float(arm0.body("turret").pos[2]),
    )
    return model, spec
