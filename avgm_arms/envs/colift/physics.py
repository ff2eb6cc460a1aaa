"""MuJoCo physics of the co-lift task: named, read-only accessors and the substep runner.

One macro-step is one call to :func:`mujoco.rollout` (C, no Python per substep). It returns the
per-substep sensor data (actuator forces, payload pose) from which the task computes energy and
success. :func:`simulate_many` runs the macro-steps of several environments in one such call, spread
over threads: each rollout starts from its own state with a zero solver warm start, so the results
do not depend on the thread count or on which thread ran which environment. Nothing here writes
the payload's pose after :meth:`ColiftPhysics.reset`.
"""

from __future__ import annotations

import mujoco
import numpy as np
from mujoco import rollout

from avgm_arms.envs.base import PhysicsError
from avgm_arms.envs.colift.scene import ARM_JOINTS, SceneSpec, build_scene

STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS
# Warnings that mean the integration is no longer trustworthy.
_UNSTABLE = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL)


class ColiftPhysics:
    """Model, data and index arrays for N arms and one payload."""

    def __init__(self, n_arms, lift_force, min_lifters, weight_margin, timestep, press_force, layout="ring"):
        self.model, self.spec = build_scene(n_arms, lift_force, min_lifters, weight_margin, timestep, press_force,
                                            layout)
        self.data = mujoco.MjData(self.model)
        m, n = self.model, n_arms
        name = lambda obj, s: mujoco.mj_name2id(m, obj, s)  # noqa: E731
        J = mujoco.mjtObj.mjOBJ_JOINT
        A = mujoco.mjtObj.mjOBJ_ACTUATOR
        # (N, 3) joint qpos / qvel addresses and actuator ids of yaw, lift, reach
        joints = np.array([[name(J, f"arm_{i}/{j}") for j in ARM_JOINTS] for i in range(n)])
        self.qpos_adr = m.jnt_qposadr[joints]
        self.qvel_adr = m.jnt_dofadr[joints]
        self.act_ids = np.array([[name(A, f"arm_{i}/{j}") for j in ARM_JOINTS] for i in range(n)])
        self.suction_ids = np.array([name(A, f"arm_{i}/suction") for i in range(n)])
        self.grip_sites = np.array([name(mujoco.mjtObj.mjOBJ_SITE, f"arm_{i}/grip") for i in range(n)])
        self.handle_sites = np.array([name(mujoco.mjtObj.mjOBJ_SITE, f"handle_{i}") for i in range(n)])
        self.payload_body = name(mujoco.mjtObj.mjOBJ_BODY, "payload")
        self.base_pos = np.stack([m.body(f"arm_{i}/base").pos for i in range(n)])  # (N, 3) world

        def sens(sensor: str) -> slice:
            k = name(mujoco.mjtObj.mjOBJ_SENSOR, sensor)
            return slice(m.sensor_adr[k], m.sensor_adr[k] + m.sensor_dim[k])

        self.force_sensors = np.array([[sens(f"arm_{i}/{j}_force").start for j in ARM_JOINTS] for i in range(n)])
        self.payload_pos_sensor = sens("payload_pos")
        self.payload_quat_sensor = sens("payload_quat")
        self.state = np.empty(mujoco.mj_stateSize(m, STATE))
        self.rest_height = 0.0

    # -- reset and stepping ----------------------------------------------------------------------
    def reset(self, arm_yaw: np.ndarray, arm_lift: np.ndarray, payload_xy: np.ndarray, payload_yaw: float,
              settle_steps: int) -> None:
        """Place arms (retracted) and payload, then let the payload settle on the floor."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self.qpos_adr[:, 0]] = arm_yaw
        d.qpos[self.qpos_adr[:, 1]] = arm_lift
        d.qpos[self.qpos_adr[:, 2]] = 0.0
        adr = m.jnt_qposadr[m.body_jntadr[self.payload_body]]
        d.qpos[adr:adr + 3] = [payload_xy[0], payload_xy[1], 0.0]
        d.qpos[adr + 3:adr + 7] = [np.cos(payload_yaw / 2), 0, 0, np.sin(payload_yaw / 2)]
        d.ctrl[self.act_ids] = d.qpos[self.qpos_adr]
        d.ctrl[self.suction_ids] = 0.0
        mujoco.mj_forward(m, d)
        mujoco.mj_step(m, d, settle_steps)
        d.time = 0.0
        self.rest_height = float(d.xpos[self.payload_body, 2])
        self.rest_handle_z = d.site_xpos[self.handle_sites, 2].copy()

    def simulate(self, control: np.ndarray) -> np.ndarray:
        """Run ``len(control)`` substeps with the given (substeps, nu) controls; return sensor data.

        Returns (substeps, nsensordata): the sensors after every substep. ``data`` holds the final state.
        """
        return simulate_many([self], control[None], threads=0)[0]

    def _begin(self) -> np.ndarray:
        mujoco.mj_getState(self.model, self.data, self.state, STATE)
        return self.state

    def _end(self, states: np.ndarray, control: np.ndarray) -> None:
        m, d = self.model, self.data
        mujoco.mj_setState(m, d, states[-1], STATE)
        d.ctrl[:] = control[-1]  # not part of the state; the rollout may have run on another data
        mujoco.mj_forward(m, d)
        self._last_states = states

    @property
    def last_states(self) -> np.ndarray:
        """(S, nstate) physics state after every substep of the last :meth:`simulate` (for recording)."""
        return self._last_states

    def body_poses(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions (F, nbody, 3) and quaternions (F, nbody, 4, wxyz) for recorded states.

        Runs forward kinematics on a scratch ``MjData``; the simulation's own data is untouched.
        """
        m = self.model
        if not hasattr(self, "_scratch"):
            self._scratch = mujoco.MjData(m)
        d = self._scratch
        pos = np.empty((len(states), m.nbody, 3))
        quat = np.empty((len(states), m.nbody, 4))
        for f, state in enumerate(states):  # recording only: a few frames per macro-step
            mujoco.mj_setState(m, d, state, STATE)
            mujoco.mj_kinematics(m, d)
            pos[f], quat[f] = d.xpos, d.xquat
        return pos, quat

    def restore(self, substep: int) -> None:
        """Rewind ``data`` to the state after ``substep`` of the last :meth:`simulate` (episode end)."""
        mujoco.mj_setState(self.model, self.data, self._last_states[substep], STATE)
        mujoco.mj_forward(self.model, self.data)

    # -- named read-only accessors ----------------------------------------------------------------
    @property
    def joint_pos(self) -> np.ndarray:
        """(N, 3) yaw, lift, reach positions."""
        return self.data.qpos[self.qpos_adr].copy()

    @property
    def joint_vel(self) -> np.ndarray:
        return self.data.qvel[self.qvel_adr].copy()

    @property
    def grip_pos(self) -> np.ndarray:
        """(N, 3) world position of each gripper's suction pad."""
        return self.data.site_xpos[self.grip_sites].copy()

    @property
    def handle_pos(self) -> np.ndarray:
        """(N, 3) world position of the top centre of each arm's handle."""
        return self.data.site_xpos[self.handle_sites].copy()

    @property
    def suction(self) -> np.ndarray:
        """(N,) suction command, 0 or 1."""
        return self.data.ctrl[self.suction_ids].copy()

    @property
    def payload_pos(self) -> np.ndarray:
        return self.data.xpos[self.payload_body].copy()

    @property
    def payload_quat(self) -> np.ndarray:
        return self.data.xquat[self.payload_body].copy()

    @property
    def payload_linvel(self) -> np.ndarray:
        adr = self.model.jnt_dofadr[self.model.body_jntadr[self.payload_body]]
        return self.data.qvel[adr:adr + 3].copy()

    def lift_and_tilt(self, sensors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-substep payload lift (m above rest) and tilt (rad) from (S, nsensordata) sensors."""
        z = sensors[:, self.payload_pos_sensor][:, 2]
        q = sensors[:, self.payload_quat_sensor]
        cos_tilt = np.clip(1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1.0, 1.0)
        return z - self.rest_height, np.arccos(cos_tilt)

    def effort(self, sensors: np.ndarray) -> np.ndarray:
        """(S, N) sum over each arm's joint actuators of (force / force limit)^2, per substep."""
        forces = sensors[:, self.force_sensors]  # (S, N, 3)
        return np.sum((forces / self.spec.force_limits) ** 2, axis=-1)


_POOLS: dict[int, rollout.Rollout] = {}


def simulate_many(physics: list[ColiftPhysics], controls: np.ndarray, threads: int) -> list[np.ndarray]:
    """One macro-step of every simulation in ``physics`` (models of one size signature), with
    controls (E, substeps, nu), in one :func:`mujoco.rollout` call on ``threads`` threads (0: the
    calling thread). Returns each one's (substeps, nsensordata) sensors; each ``data`` holds its
    final state. Raises :class:`PhysicsError` if any became unstable."""
    threads = min(threads, len(physics))  # the envs still running may be fewer
    threads = 0 if threads <= 1 else threads
    pool = _POOLS.get(threads)
    if pool is None:
        pool = _POOLS[threads] = rollout.Rollout(nthread=threads)
    scratch = [p.data for p in physics[: max(threads, 1)]]  # rollout sets every state it starts from
    for d in scratch:
        for w in _UNSTABLE:
            d.warning[w].number = 0
    initial = np.stack([p._begin() for p in physics])
    m = physics[0].model
    nbatch, nstep = controls.shape[:2]
    states = np.empty((nbatch, nstep, initial.shape[1]))
    sensors = np.empty((nbatch, nstep, m.nsensordata))
    # shapes and dtypes are ours (float64, C order), so the wrapper's checks are skipped
    pool.rollout([p.model for p in physics], scratch, np.ascontiguousarray(initial),
                 np.ascontiguousarray(controls, dtype=np.float64), skip_checks=True, nstep=nstep, state=states,
                 sensordata=sensors, chunk_size=max(1, nbatch // (max(threads, 1) * 10)))
    if any(d.warning[w].number for d in scratch for w in _UNSTABLE) or not np.all(np.isfinite(states[:, -1])):
        raise PhysicsError("MuJoCo reported an unstable simulation (bad qacc/qpos/qvel)")
    for p, st, control in zip(physics, states, controls):
        p._end(st, control)
    return list(sensors)
