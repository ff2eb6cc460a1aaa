"""Macro-action controllers: each turns one discrete macro-action into joint targets for a macro-step.

Targets are set at a few waypoints and linearly interpolated into a (substeps, nu) control array,
built with numpy once per macro-step; the position actuators' force limits do the rest.
"""

from __future__ import annotations

import numpy as np

ACTIONS = ("idle", "reach", "grasp_lift", "release", "lower")
IDLE, REACH, GRASP_LIFT, RELEASE, LOWER = range(len(ACTIONS))

RETRACT_LIFT = 0.25  # lift joint position of a retracted arm (pad well above the handles)
HOVER = 0.05  # height above the handle top at which the pad travels before descending
PRESS = 0.002  # the reach target sits this far below the handle top: light contact
LIFT_OVERSHOOT = 0.05  # grasp_lift aims this far above the target height, so it drives at the limit
LOWER_STEP = 0.05  # how far "lower" moves the pad down


def inverse_kinematics(handle_world: np.ndarray, base_pos: np.ndarray, base_heading: np.ndarray,
                       gripper_offset: float, turret_height: float) -> np.ndarray:
    """(N, 3) joint targets (yaw, lift, reach) that put each pad on its handle's top centre."""
    d = handle_world[:, :2] - base_pos[:, :2]
    c, s = np.cos(base_heading), np.sin(base_heading)
    local_x = c * d[:, 0] + s * d[:, 1]
    local_y = -s * d[:, 0] + c * d[:, 1]
    yaw = np.arctan2(local_y, local_x)
    reach = np.hypot(local_x, local_y) - gripper_offset
    lift = handle_world[:, 2] - base_pos[:, 2] - turret_height
    return np.stack([yaw, lift, reach], axis=1)


def macro_targets(actions: np.ndarray, q: np.ndarray, on_handle: np.ndarray, suction: np.ndarray,
                  lift_to: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Waypoints for every arm.

    Args:
        actions: (N,) macro-action indices.
        q: (N, 3) current joint positions.
        on_handle: (N, 3) joint positions that put each pad on its handle (from IK).
        suction: (N,) current suction command.
        lift_to: (N,) lift joint position that holds the payload at the target height.
    Returns:
        mid (N, 3) targets reached at the half-way waypoint, end (N, 3) targets at the end, and the
        (N,) suction command for the macro-step.
    """
    mid, end = q.copy(), q.copy()
    grip = suction.copy()

    m = actions == REACH  # travel at hover height, then descend onto the handle
    hover = on_handle[m].copy()
    hover[:, 1] = np.maximum(q[m, 1], on_handle[m, 1] + HOVER)
    mid[m] = hover
    end[m] = on_handle[m] - np.array([0.0, PRESS, 0.0])

    m = actions == GRASP_LIFT  # suction on and drive up at the force limit
    grip[m] = 1.0
    mid[m, 1] = end[m, 1] = lift_to[m] + LIFT_OVERSHOOT

    m = actions == RELEASE  # suction off, rise clear, retract
    grip[m] = 0.0
    mid[m, 1] = np.maximum(q[m, 1] + HOVER, on_handle[m, 1] + HOVER)
    end[m, 1] = RETRACT_LIFT
    end[m, 2] = 0.0

    m = actions == LOWER  # set the payload (or the pad) down gently, keeping the grasp
    mid[m, 1] = end[m, 1] = q[m, 1] - LOWER_STEP
    return mid, end, grip


def control_array(q: np.ndarray, mid: np.ndarray, end: np.ndarray, grip: np.ndarray, step: np.ndarray,
                  substeps: int, act_ids: np.ndarray, suction_ids: np.ndarray, ctrl_low: np.ndarray,
                  ctrl_high: np.ndarray, nu: int) -> np.ndarray:
    """(substeps, nu) controls: q -> mid in the first half, mid -> end in the second.

    Each half ramps over its first ``RAMP`` fraction and then holds, so the joints settle on the
    waypoint before the next one starts. Arms flagged in ``step`` (N,) jump to their targets at once
    (grasp_lift: drive at the force limit).
    """
    half = substeps // 2
    start = np.where(step[:, None], mid, q).ravel()
    mid, end = mid.ravel(), end.ravel()
    targets = np.empty((substeps, start.size))  # (S, N * 3), actuator order of act_ids
    np.multiply(_ramp_t(half), mid - start, out=targets[:half])
    targets[:half] += start
    np.multiply(_ramp_t(substeps - half), end - mid, out=targets[half:])
    targets[half:] += mid
    control = np.empty((substeps, nu))
    control[:, act_ids.ravel()] = targets
    control[:, suction_ids] = grip
    np.maximum(control, ctrl_low, out=control)  # np.clip, without its per-call overhead
    return np.minimum(control, ctrl_high, out=control)


RAMP = 0.6


_RAMPS: dict[int, np.ndarray] = {}


def _ramp_t(steps: int) -> np.ndarray:
    """(steps, 1) ramp fractions: linear over the first ``RAMP`` of the steps, then 1 (cached)."""
    t = _RAMPS.get(steps)
    if t is None:
        t = _RAMPS[steps] = np.minimum(np.arange(1, steps + 1) / (RAMP * steps), 1.0)[:, None]
    return t
