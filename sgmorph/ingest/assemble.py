"""From raw streams to sgmorph episodes: split into episodes, check, convert units, derive
(pitch from a quaternion, velocities by differentiation), resample every signal to the
control rate and normalise as the simulator's observation does."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sgmorph.errors import ImportDataError
from sgmorph.ingest.mapping import Mapping, Signal
from sgmorph.ingest.recording import TABLE, Segment, Stream, lookup, times
from sgmorph.ingest.validate import Place, check_finite, check_range, check_times, time_source
from sgmorph.morphology import Morphology
from sgmorph.morphology.task import (
    FALL_REWARD,
    LINEAR_VELOCITY_SCALE,
    global_state,
    has_fallen,
    locomotion_reward,
    node_states,
)
from sgmorph.store import Episode


RANGE_SLACK = 0.05
"""Joint angles may leave the motor range by this fraction of it before an import is refused:
PyBullet's joint limits are soft, and the simulator's own episodes reach 1.01 of the range."""


@dataclass(frozen=True)
class Series:
    """One signal of one episode at its own sample times (ns), in SI or observation units;
    `row0` is the row (message) of the recording its first sample is."""

    t: np.ndarray
    v: np.ndarray
    row0: int = 0


def pd_torque(target: np.ndarray, q: np.ndarray, qd: np.ndarray, kp: float, kd: float) -> np.ndarray:
    """The torque (N·m) a PD position controller applies: τ = kp (q* − q) − kd q̇, with the
    position target q* and the joint position q in rad (one zero for both), q̇ in rad/s."""
    return kp * (target - q) - kd * qd


def position_action(target: np.ndarray, q: np.ndarray, qd: np.ndarray, kp: float, kd: float,
                    max_torque: float) -> np.ndarray:
    """action.kind position: the PD torque normalised as a torque command, a = clip(τ / max_torque,
    −1, 1); the clip is the motor saturating at its torque limit (docs/importing.md)."""
    return np.clip(pd_torque(target, q, qd, kp, kd) / max_torque, -1.0, 1.0)


def quaternion_pitch(q: np.ndarray, order: str) -> np.ndarray:
    """Pitch (rotation about y, rad) of quaternions [n, 4] given in `order` (ROS: xyzw)."""
    x, y, z, w = (q[:, order.index(c)] for c in "xyzw")
    norm = np.sqrt(x * x + y * y + z * z + w * w)
    return np.arcsin(np.clip(2.0 * (w * y - z * x) / (norm * norm), -1.0, 1.0))


def _raw(segment: Segment, sig: Signal) -> tuple[Stream, np.ndarray]:
    """The stream and raw values ([n], or [n, 4] for a quaternion) of a signal."""
    if sig.fields:
        parts = [lookup(segment, sig, name) for name in sig.fields]
        return parts[0][0], np.stack([p[1] for p in parts], axis=1)
    if sig.derive == "quaternion_pitch":
        stream = segment.streams.get(sig.topic or TABLE)
        values = None if stream is None else stream.fields.get(sig.field or "")
        if stream is None or values is None:
            lookup(segment, sig)  # raises the message naming what is missing
        if values is None or values.ndim != 2 or values.shape[1] != 4:
            raise ImportDataError(f"{segment.where}: field '{sig.field}' ({sig.where}) is not a quaternion (4 components)")
        return stream, values
    return lookup(segment, sig)


class EpisodeBuilder:
    """Builds the episodes of one segment for one morphology."""

    def __init__(self, mapping: Mapping, morphology: Morphology, rate_hz: float) -> None:
        self.mapping, self.morphology, self.rate_hz = mapping, morphology, rate_hz
        self.dt_ns = 1e9 / rate_hz

    def _times(self, segment: Segment, sig: Signal) -> tuple[str, np.ndarray, np.ndarray]:
        stream, values = _raw(segment, sig)
        return stream.name, times(stream, len(values), self.rate_hz), values

    def slices(self, segment: Segment) -> list[dict[str, slice]]:
        """Row slices of every stream, one dict per episode, by the mapping's split rule."""
        m = self.mapping
        lengths = {n: (len(s.time_ns) if s.time_ns is not None else max(len(v) for v in s.fields.values()))
                   for n, s in segment.streams.items()}
        if m.split == "file":
            return [{n: slice(0, k) for n, k in lengths.items()}]
        key = m.split_topic or (TABLE if TABLE in segment.streams else m.joint_topic or next(iter(segment.streams)))
        stream = segment.streams[key]
        t = times(stream, lengths[key], self.rate_hz)
        if m.split == "gap":
            cuts = np.flatnonzero(np.diff(t) > m.gap_s * 1e9) + 1
        elif m.split == "column":
            v = stream.fields[m.split_field]
            cuts = np.flatnonzero(v[1:] != v[:-1]) + 1
        else:
            done = np.any([stream.fields[f].reshape(len(t), -1).any(axis=1) for f in m.flags], axis=0)
            cuts = np.flatnonzero(done[:-1]) + 1
        bounds = [0, *cuts.tolist(), len(t)]
        out = []
        for lo, hi in zip(bounds[:-1], bounds[1:]):
            rows = {key: slice(lo, hi)}
            for name, s in segment.streams.items():
                if name != key:
                    tx = times(s, lengths[name], self.rate_hz)
                    rows[name] = slice(int(np.searchsorted(tx, t[lo], "left")), int(np.searchsorted(tx, t[hi - 1], "right")))
            out.append(rows)
        return out

    def series(self, segment: Segment, sig: Signal, rows: dict[str, slice], episode: int, t0: int) -> Series:
        """The checked, converted (and derived) samples of one signal in one episode."""
        name, t, values = self._times(segment, sig)
        part = rows[name]
        t, values = t[part], values[part]
        first = part.start or 0
        place = Place(segment, name, sig.field or ",".join(sig.fields or ()), sig, episode, t0)
        if len(t) == 0:
            raise ImportDataError(f"{segment.where}: episode {episode}: {place.field} ({sig.where}) has no samples")
        check_times(place, t, first, time_source(self.mapping, name))
        check_finite(place, t, values, first)
        if sig.derive == "quaternion_pitch":
            values = quaternion_pitch(values, sig.order)
        elif sig.derive == "diff":
            values = self.diff(t, values)
        values = sig.convert(values)
        check_range(place, t, values, first, sig.range)
        return Series(t, values, first)

    @staticmethod
    def diff(t: np.ndarray, values: np.ndarray) -> np.ndarray:
        """Time derivative (per second) of samples at times t (ns); zero for a single sample."""
        if len(values) < 2:
            return np.zeros_like(values, dtype=np.float64)
        return np.gradient(values.astype(np.float64), (t - t[0]) / 1e9)

    def grid(self, states: list[Series], steps: list[Series]) -> np.ndarray:
        """Control-rate times covered by every signal; step signals (held) cover one step more."""
        tol = 1e-3 * self.dt_ns
        start = max(int(s.t[0]) for s in states + steps)
        end = min([int(s.t[-1]) for s in states] + [int(s.t[-1] + self.dt_ns) for s in steps])
        count = int(np.floor((end - start + tol) / self.dt_ns)) + 1 if end >= start else 0
        return start + np.round(np.arange(count) * self.dt_ns).astype(np.int64)

    def linear(self, s: Series, grid: np.ndarray) -> np.ndarray:
        return np.interp((grid - grid[0]).astype(np.float64), (s.t - grid[0]).astype(np.float64), s.v)

    def hold(self, s: Series, grid: np.ndarray) -> np.ndarray:
        idx = np.searchsorted(s.t, grid + 1e-3 * self.dt_ns, side="right") - 1
        return s.v[np.clip(idx, 0, len(s.v) - 1)]

    def build(self, segment: Segment, rows: dict[str, slice], episode: int, t0: int) -> tuple[Episode | None, str | None]:
        """One episode (or None and the reason it was skipped)."""
        m, morph = self.mapping, self.morphology
        nodes = [m.nodes[n] for n in morph.graph.nodes]
        g = {k: self.series(segment, s, rows, episode, t0) for k, s in m.global_signals.items()}
        q = [self.series(segment, n.position, rows, episode, t0) for n in nodes]
        qd = [self.series(segment, n.velocity, rows, episode, t0) if n.velocity else Series(p.t, self.diff(p.t, p.v))
              for n, p in zip(nodes, q)]
        cmd = [self.series(segment, n.command, rows, episode, t0) for n in nodes]
        reward = self.series(segment, m.reward, rows, episode, t0) if m.reward else None
        flag = self.series(segment, m.terminated, rows, episode, t0) if m.terminated else None
        steps = cmd + [s for s in (reward, flag) if s is not None]
        if not m.allow_out_of_range:
            self._check_joint_range(segment, episode, q, t0)
        grid = self.grid(list(g.values()) + q + qd, steps)
        if len(grid) < m.min_steps + 1:
            return None, f"{segment.where}: episode {episode}: {max(len(grid) - 1, 0)} steps at {self.rate_hz:g} Hz, fewer than min_steps {m.min_steps}; skipped"
        gv = {k: self.linear(s, grid) for k, s in g.items()}
        if m.global_signals["height"].relative_to_start:
            gv["height"] = gv["height"] - gv["height"][0]
        qv = np.stack([self.linear(s, grid) for s in q], axis=1)
        qdv = np.stack([self.linear(s, grid) for s in qd], axis=1)
        action = np.stack([self.hold(s, grid[:-1]) for s in cmd], axis=1)
        if m.action_kind == "torque":
            action = action / float(morph.motor["max_torque"])
        elif m.action_kind == "position":
            action = position_action(action, qv[:-1], qdv[:-1], m.action_kp, m.action_kd, float(morph.motor["max_torque"]))
        self._check_action(segment, episode, action, grid, t0)
        if m.values == "physical":
            if m.joint_zero == "straight":
                qv = qv - np.array([s.rest_angle for s in morph.node_specs])
            obs_g = global_state(*(gv[k] for k in ("height", "x_velocity", "pitch", "pitch_velocity", "z_velocity")))
            obs_n = node_states(qv, qdv, float(morph.motor["range"]))
            vx = gv["x_velocity"]
        else:
            obs_g = np.stack([gv[k] for k in ("height", "x_velocity", "pitch", "pitch_velocity", "z_velocity")], axis=1)
            obs_n = np.stack([qv, qdv], axis=-1)
            vx = gv["x_velocity"] / LINEAR_VELOCITY_SCALE
        if flag is not None:  # a per-step flag; the flag of the final state also ends the last step
            terminated = self.hold(flag, grid[:-1]) != 0
            terminated[-1] |= bool(self.hold(flag, grid[-1:])[0] != 0)
        else:
            terminated = has_fallen(gv["pitch"][1:], float(morph.termination.get("max_abs_pitch", 1.25)))
        end = int(np.argmax(terminated)) + 1 if terminated.any() else len(grid) - 1
        r = self.hold(reward, grid[:-1]) if reward is not None else np.where(terminated, FALL_REWARD, locomotion_reward(vx[1:]))
        truncated = np.zeros(end, dtype=bool)
        truncated[-1] = not terminated[end - 1]
        return Episode(
            obs_global=obs_g[:end].astype(np.float32),
            obs_nodes=obs_n[:end].astype(np.float32),
            action=action[:end].astype(np.float32),
            reward=r[:end].astype(np.float32),
            next_obs_global=obs_g[1 : end + 1].astype(np.float32),
            next_obs_nodes=obs_n[1 : end + 1].astype(np.float32),
            terminated=terminated[:end].copy(),
            truncated=truncated,
            timestamp_ns=grid[:end].astype(np.int64),
            control_dt=1.0 / self.rate_hz,
            source="lab",
            policy="recorded",
        ), None

    def _check_joint_range(self, segment: Segment, episode: int, q: list[Series], t0: int) -> None:
        """Joint angles (per node, as recorded) inside the motor range, up to RANGE_SLACK: else
        one error with how many rows are outside and the worst value."""
        morph, m = self.morphology, self.mapping
        r = float(morph.motor["range"])
        counts: list[str] = []
        worst = (0.0, "", 0, 0, 0.0)
        for spec, s in zip(morph.node_specs, q):
            if m.values == "observation":  # already a fraction of the range
                angle = fraction = s.v
            else:
                angle = s.v - spec.rest_angle if m.joint_zero == "straight" else s.v
                fraction = angle / r
            outside = np.abs(fraction) > 1.0 + RANGE_SLACK
            if outside.any():
                counts.append(f"{spec.name} in {int(outside.sum())} of {len(outside)} rows")
                i = int(np.argmax(np.abs(fraction)))
                if abs(fraction[i]) > abs(worst[0]):
                    worst = (float(fraction[i]), spec.name, s.row0 + i, int(s.t[i]), float(angle[i]))
        if counts:
            fraction, node, row, t, angle = worst
            value = f"{fraction:.3g} of the range" if m.values == "observation" else f"{angle:.4g} rad ({fraction:.2f} of the range)"
            raise ImportDataError(
                f"{segment.where}: episode {episode}: joint angles outside the motor range (±{r:g} rad from the rest pose): "
                f"{', '.join(counts)}; worst: {node} at row "
                f"{row} (t={(t - t0) / 1e9:.3f} s), {value}; check joints.unit, zero and scale (sgmorph envs --detail), "
                "or set joints.allow_out_of_range: true"
            )

    def _check_action(self, segment: Segment, episode: int, action: np.ndarray, grid: np.ndarray, t0: int) -> None:
        bad = np.abs(action) > 1.0 + 1e-6
        if bad.any():
            k, j = (int(v[0]) for v in np.nonzero(bad))
            node = self.morphology.graph.nodes[j]
            raise ImportDataError(
                f"{segment.where}: episode {episode}, step {k} (t={(grid[k] - t0) / 1e9:.3f} s): action of node "
                f"'{node}' is {action[k, j]:.4g}, outside [-1, 1] (action.kind: {self.mapping.action_kind})"
            )
