"""A gymnasium environment for one (family, graph, design) robot in PyBullet."""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from sgmorph.sim.bullet import pybullet as p

from sgmorph.errors import DesignError, SgmorphError
from sgmorph.morphology import Morphology, get_morphology
from sgmorph.sim.builder import ROOT_JOINTS, build_robot, build_terrain
from sgmorph.sim.camera import Framing, camera_image, frame_robot, side_view
from sgmorph.morphology.task import (
    CONTROL_DT,
    EPISODE_STEPS,
    FALL_REWARD,
    FRAME_SKIP,
    GLOBAL_DIM,
    GRAVITY,
    NODE_DIM,
    global_state,
    has_fallen,
    locomotion_reward,
    node_states,
    observation_size,
)

SUBSTEPS = FRAME_SKIP
"""Physics steps per env step (time step CONTROL_DT / SUBSTEPS)."""
START_CLEARANCE = 0.02
RESET_NOISE = 0.05


def joint_spring_torque(q: np.ndarray, qd: np.ndarray, stiffness: float, horizon: float = CONTROL_DT) -> np.ndarray:
    """The joint spring towards the rest angle, -k (q + h q̇).

    The torque is held for a whole control step, so it uses the position predicted one
    step ahead (as in stable PD control): an explicit -k q is unstable for light limbs at
    60 Hz (docs/decisions.md).
    """
    return -stiffness * (q + horizon * qd)


class ActionError(SgmorphError, ValueError):
    """An action the robot cannot take: the wrong number of values, NaN or infinite ones."""


def check_action(action: Any, num_nodes: int) -> np.ndarray:
    """The action as float64 [num_nodes]; ActionError (a ValueError) for another size or a
    non-finite value, which PyBullet would turn into NaN states without a word."""
    a = np.asarray(action, dtype=np.float64)
    if a.size != num_nodes:
        raise ActionError(f"an action has one value per node: {num_nodes}, got {a.size}")
    a = a.reshape(num_nodes)
    if not np.isfinite(a).all():
        raise ActionError(f"action {a.tolist()} is not finite; actions are numbers in [-1, 1]")
    return a


class MorphEnv(gym.Env):
    """Locomotion with a robot built from (G, ξ).

    Observation: flat float32 vector [s^g (5), s^0 (2), ..., s^{N-1} (2)]; `split_observation`
    gives the global/per-node parts. Action: one torque command in [-1, 1] per node.
    Episodes last 600 steps (truncation) and end early with reward -1 when the torso
    pitch leaves ±max_abs_pitch (termination).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1 / CONTROL_DT))}
    GLOBAL_DIM = GLOBAL_DIM
    NODE_DIM = NODE_DIM

    def __init__(
        self,
        morphology: Morphology,
        design: Sequence[float] | np.ndarray,
        render_mode: str | None = None,
        max_steps: int = EPISODE_STEPS,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} is not supported; MorphEnv renders "
                             f"{', '.join(map(repr, self.metadata['render_modes']))} (or None: no rendering)")
        self.morphology = morphology
        self.design = morphology.validate_design(design)
        self.design_features = morphology.design_space.node_features(self.design)
        self.num_nodes = morphology.dof
        self.render_mode = render_mode
        self.max_steps = max_steps
        motor = morphology.motor
        self._max_torque = float(motor["max_torque"])
        self._stiffness = float(motor["stiffness"])
        self._range = float(motor["range"])
        self._max_abs_pitch = float(morphology.termination.get("max_abs_pitch", 1.25))

        self._client = p.connect(p.DIRECT)
        p.setGravity(0, 0, GRAVITY, physicsClientId=self._client)
        p.setPhysicsEngineParameter(fixedTimeStep=CONTROL_DT / SUBSTEPS, numSubSteps=1, physicsClientId=self._client)
        visual = render_mode == "rgb_array"
        build_terrain(self._client, morphology, visual=visual)
        self._robot = build_robot(self._client, morphology, self.design, visual=visual)
        self._joints = list(range(ROOT_JOINTS + self.num_nodes))
        self._node_joints = self._joints[ROOT_JOINTS:]
        self.start_height = self._start_height()

        obs_dim = observation_size(self.num_nodes)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(self.num_nodes,), dtype=np.float32)
        self._steps = 0
        self._x = 0.0
        self._state = self._read()

    def _start_height(self) -> float:
        """Torso height at which the lowest point of the rest pose clears the ground."""
        for j in self._joints:
            p.resetJointState(self._robot, j, 0.0, 0.0, physicsClientId=self._client)
        lowest = min(
            p.getAABB(self._robot, j, physicsClientId=self._client)[0][2] for j in range(ROOT_JOINTS - 1, len(self._joints))
        )
        return -lowest + START_CLEARANCE

    def split_observation(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(..., 5 + 2N) -> global (..., 5) and per-node (..., N, 2)."""
        obs = np.asarray(obs)
        g = obs[..., : self.GLOBAL_DIM]
        nodes = obs[..., self.GLOBAL_DIM :].reshape(*obs.shape[:-1], self.num_nodes, self.NODE_DIM)
        return g, nodes

    def _read(self) -> tuple[np.ndarray, np.ndarray]:
        states = p.getJointStates(self._robot, self._joints, physicsClientId=self._client)
        q = np.fromiter((s[0] for s in states), dtype=np.float64, count=len(states))
        qd = np.fromiter((s[1] for s in states), dtype=np.float64, count=len(states))
        return q, qd

    def _observe(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        obs = np.empty(self.GLOBAL_DIM + self.NODE_DIM * self.num_nodes, dtype=np.float32)
        obs[: self.GLOBAL_DIM] = global_state(q[1] - self.start_height, qd[0], q[2], qd[2], qd[1])
        obs[self.GLOBAL_DIM :].reshape(self.num_nodes, self.NODE_DIM)[:] = node_states(
            q[ROOT_JOINTS:], qd[ROOT_JOINTS:], self._range
        )
        return obs

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        noise_q = self.np_random.uniform(-RESET_NOISE, RESET_NOISE, self.num_nodes)
        noise_qd = self.np_random.uniform(-RESET_NOISE, RESET_NOISE, self.num_nodes)
        for j in self._joints[:ROOT_JOINTS]:
            p.resetJointState(self._robot, j, 0.0, 0.0, physicsClientId=self._client)
        p.resetJointState(self._robot, 1, self.start_height, 0.0, physicsClientId=self._client)
        for j, q0, qd0 in zip(self._node_joints, noise_q, noise_qd):
            p.resetJointState(self._robot, j, q0, qd0, physicsClientId=self._client)
        self._steps = 0
        q, qd = self._state = self._read()
        self._x = float(q[0])
        return self._observe(q, qd), {"x": self._x, "x_velocity": 0.0}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One control step; actions outside [-1, 1] are clipped, a non-finite one is an ActionError."""
        a = np.minimum(np.maximum(check_action(action, self.num_nodes), -1.0), 1.0)
        q, qd = self._state  # read after the previous physics step: nothing moved since
        torque = self._max_torque * a + joint_spring_torque(q[ROOT_JOINTS:], qd[ROOT_JOINTS:], self._stiffness)
        p.setJointMotorControlArray(self._robot, self._node_joints, p.TORQUE_CONTROL, forces=torque, physicsClientId=self._client)
        for _ in range(SUBSTEPS):
            p.stepSimulation(physicsClientId=self._client)
        q, qd = self._state = self._read()
        x_velocity = (q[0] - self._x) / CONTROL_DT
        self._x = float(q[0])
        self._steps += 1
        terminated = has_fallen(q[2], self._max_abs_pitch)
        reward = FALL_REWARD if terminated else locomotion_reward(x_velocity)
        truncated = not terminated and self._steps >= self.max_steps
        info = {"x": self._x, "x_velocity": float(x_velocity)}
        return self._observe(q, qd), float(reward), terminated, truncated, info

    def link_positions(self) -> np.ndarray:
        """World positions of the torso and every limb's joint frame, shape (1 + N, 3)."""
        links = range(ROOT_JOINTS - 1, len(self._joints))
        return np.array([p.getLinkState(self._robot, j, physicsClientId=self._client)[4] for j in links])

    def place(self, obs: np.ndarray, x: float) -> None:
        """Put the robot, without simulating, in the pose of a flat observation [5 + 2N] (torso
        height and pitch from s^g, joint angles from the node states) with the torso at x:
        how films of stored episodes replay their states."""
        g, nodes = self.split_observation(np.asarray(obs, dtype=np.float64))
        q = [x, g[0] + self.start_height, g[2], *(nodes[:, 0] * self._range)]
        for j, value in zip(self._joints, q):
            p.resetJointState(self._robot, j, float(value), 0.0, physicsClientId=self._client)

    def framing(self, aspect: float, margin: float = 1.3) -> Framing:
        """A side-on framing of the whole robot where it stands now (sgmorph.sim.camera)."""
        return frame_robot(self._client, self._robot, aspect, margin)

    def picture(self, framing: Framing, width: int, height: int) -> np.ndarray:
        """An RGB image (height, width, 3) of `framing`, side-on (needs render_mode='rgb_array')."""
        return side_view(self._client, framing, width, height)

    def render(self) -> np.ndarray | None:
        """rgb_array: the camera image, uint8 (height, width, 3); without a render mode None (gymnasium's rule)."""
        if self.render_mode != "rgb_array":
            return None
        return camera_image(self._client, self._robot)

    def close(self) -> None:
        if self._client is not None and p.isConnected(self._client):
            p.disconnect(self._client)
        self._client = None  # type: ignore[assignment]


def make_env(
    family: str,
    morphology_id: str,
    design: Sequence[float] | np.ndarray | str,
    seed: int | None = None,
    render_mode: str | None = None,
) -> MorphEnv:
    """Environment for a family's morphology; design 'random' samples one uniformly (seeded)."""
    morphology = get_morphology(family, morphology_id)
    if isinstance(design, str):
        if design != "random":
            raise DesignError(f"design must be numbers or 'random', got {design!r}")
        design = morphology.design_space.sample(seed=seed)
    return MorphEnv(morphology, design, render_mode=render_mode)
