"""Log a MuJoCo co-lift scene to Rerun: geoms once (static), body poses per recorded frame.

Entity paths:
    world/<body>/<geom>    every geom with its real shape, size and colour, posed in its body (static)
    world/<body>           the body's world pose (Transform3D) at ``hz`` frames per simulated second
    world/target           the height the payload's base must reach (static outline: drum rim or beam edges)
    world/visibility       lines from each pad to the pads it sees (per macro-step)
    payload/lift, payload/tilt   Scalars per recorded frame
"""

from __future__ import annotations

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from avgm_arms.recording.stream import Recording

G = mujoco.mjtGeom


def _entity(name: str) -> str:
    return "/".join(part for part in name.split("/") if part)


def _xyzw(wxyz: np.ndarray) -> np.ndarray:
    return np.asarray(wxyz)[..., [1, 2, 3, 0]]


def _shape(gtype: int, size: np.ndarray, color: list[int]):
    """Rerun archetype (and a local offset) drawing one MuJoCo geom."""
    if gtype == G.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=[color], fill_mode="solid"), None
    if gtype == G.mjGEOM_CYLINDER:
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=[color], fill_mode="solid"), None
    if gtype == G.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=[color], fill_mode="solid"), None
    if gtype == G.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=[color], fill_mode="solid"), None
    if gtype == G.mjGEOM_CAPSULE:  # Rerun's capsule starts at the origin and runs along +z
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], colors=[color], fill_mode="solid"), [0, 0, -size[1]]
    if gtype == G.mjGEOM_PLANE:
        return rr.Boxes3D(half_sizes=[[size[0], size[1], 0.0005]], centers=[[0, 0, -0.0005]], colors=[color],
                          fill_mode="solid"), None
    raise ValueError(f"geom type {gtype} is not drawn by the recorder")


class MujocoSceneLogger:
    """Draws the co-lift env's MuJoCo model; one instance per recording."""

    def __init__(self, rec: Recording, env, hz: float):
        self.rec, self.env = rec, env
        ph = env.physics
        self.model = ph.model
        self.dt = self.model.opt.timestep
        self.stride = max(1, min(int(round(1.0 / (hz * self.dt))), 2**31))  # tiny hz: one frame per step
        m = self.model
        self.bodies = list(range(1, m.nbody))  # the world body does not move
        self.body_paths = [f"world/{_entity(m.body(b).name)}" for b in self.bodies]
        self._frames: list[tuple] = []  # per macro-step (times, steps, pos, quat, lift, tilt), sent per episode
        rec.flushers.append(self.flush)
        self._log_static()

    def view(self) -> rrb.View:
        r = self.env.physics.spec.ring_radius
        eye = rrb.archetypes.EyeControls3D(position=[1.6 * r, -2.2 * r, 1.4 * r], look_target=[0, 0, 0.08])
        return rrb.Spatial3DView(origin="world", name="co-lift", eye_controls=eye)

    def series_views(self) -> list[rrb.View]:
        return [rrb.TimeSeriesView(origin="payload", contents="$origin/lift", name="payload lift (m)"),
                rrb.TimeSeriesView(origin="payload", contents="$origin/tilt", name="payload tilt (deg)")]

    def _log_static(self) -> None:
        m, log = self.model, self.rec.rec.log
        log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for g in range(m.ngeom):
            body = m.geom_bodyid[g]
            name = m.geom(g).name or f"geom_{g}"
            leaf = name.split("/")[-1]
            parent = "world" if body == 0 else f"world/{_entity(m.body(body).name)}"
            color = [int(c) for c in np.round(255 * m.geom_rgba[g])]
            shape, offset = _shape(m.geom_type[g], m.geom_size[g], color)
            path = f"{parent}/{leaf}"
            pos = m.geom_pos[g] + (0 if offset is None else _rotate(m.geom_quat[g], offset))
            log(path, rr.Transform3D(translation=pos, quaternion=_xyzw(m.geom_quat[g])), static=True)
            log(path, shape, static=True)
        # target height: the payload's outline (the drum's rim, the beam's edges) at rest height + target height
        spec, cfg = self.env.physics.spec, self.env.cfg
        z = self.env.physics.rest_height + cfg.target_height
        ring = np.concatenate([spec.outline, np.full((len(spec.outline), 1), z)], axis=1)
        log("world/target", rr.LineStrips3D([ring], colors=[[40, 200, 80]], radii=[0.002]), static=True)

    def log_reset(self) -> None:
        """Poses right after reset (one frame)."""
        d = self.env.physics.data
        t, step = np.array([self.rec.sim_time]), np.array([self.rec.macro_step])
        self._frames.append((t, step, d.xpos[None, 1:].copy(), d.xquat[None, 1:].copy(), np.zeros(1), np.zeros(1)))

    def log_step(self, infos: dict, t0: float) -> None:
        """Frames of the macro-step just run (sampled at ``hz``), starting at simulated time ``t0``."""
        sub = self.env.last_substeps
        n = len(sub["states"])
        idx = np.arange(self.stride - 1, n, self.stride)
        if idx.size == 0 or idx[-1] != n - 1:
            idx = np.append(idx, n - 1)  # always include the step's last frame
        pos, quat = self.env.physics.body_poses(sub["states"][idx])
        step = np.full(len(idx), self.rec.macro_step + 1)  # the macro-step being run
        self._frames.append((t0 + (idx + 1) * self.dt, step, pos[:, 1:], quat[:, 1:], sub["lift"][idx],
                             np.rad2deg(sub["tilt"][idx])))
        self._log_visibility(infos, t0 + n * self.dt)

    def flush(self) -> None:
        """Send the buffered frames: one Transform3D column per body, one Scalars column per series."""
        if not self._frames:
            return
        times, steps, pos, quat, lift, tilt = (np.concatenate(x) for x in zip(*self._frames))
        self._frames.clear()
        cols = self.rec.time_columns(times, steps, np.full(len(times), self.rec.episode))
        send = self.rec.rec.send_columns
        for k, path in enumerate(self.body_paths):
            send(path, indexes=cols, columns=rr.Transform3D.columns(translation=pos[:, k], quaternion=_xyzw(quat[:, k])))
        send("payload/lift", indexes=cols, columns=rr.Scalars.columns(scalars=lift))
        send("payload/tilt", indexes=cols, columns=rr.Scalars.columns(scalars=tilt))

    def _log_visibility(self, infos: dict, t: float) -> None:
        grip = self.env.physics.grip_pos
        lines = [[grip[i], grip[j]] for i, a in enumerate(self.rec.agents)
                 for j in np.flatnonzero(infos[a]["visible"]) if i < j]
        self.rec.set_time(t, self.rec.macro_step + 1)
        self.rec.rec.log("world/visibility", rr.LineStrips3D(lines, colors=[[250, 120, 40]], radii=[0.002]))


def _rotate(wxyz: np.ndarray, v) -> np.ndarray:
    out = np.empty(3)
    mujoco.mju_rotVecQuat(out, np.asarray(v, dtype=float), np.asarray(wxyz, dtype=float))
    return out
