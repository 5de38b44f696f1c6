"""Pictures and films of robots, side-on (sgmorph.sim.camera; works headless).

- `render_design`: a PNG of a robot (G, ξ) in its start pose.
- `film_episode`: a GIF or MP4 of a stored episode. The film replays the episode's stored
  *states*, not its actions: each frame places the robot in the pose of one observation
  (torso height and pitch, joint angles) with the torso at the x position integrated from
  the stored x-velocity. That shows exactly what was recorded, also for episodes imported
  from a real robot, whose actions a simulator would not reproduce.
"""

from __future__ import annotations

import itertools
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from sgmorph.errors import SgmorphError
from sgmorph.morphology import Morphology, find_family
from sgmorph.morphology.task import CONTROL_DT, LINEAR_VELOCITY_SCALE
from sgmorph.outputs import OutputError, save_figure, write_atomic
from sgmorph.sim.camera import HEIGHT, WIDTH, Framing
from sgmorph.sim.env import MorphEnv
from sgmorph.store import Store
from sgmorph.store.catalog import sql_str

VIDEO_FORMATS = {".gif": 3, ".mp4": 2}
"""Film suffixes and the env steps per frame: real-time playback at about 20 fps (a GIF's frame
delay is counted in 1/100 s, and players slow down delays under 0.02 s) and 30 fps (MP4)."""
GIF_SIZE = (480, 300)


class VideoError(SgmorphError):
    """An episode cannot be filmed (unknown episode id, no encoder for the format)."""


def render_design(morphology: Morphology, design: Sequence[float] | np.ndarray, path: str | Path) -> Path:
    """Save a PNG of the robot (G, ξ) in its start pose; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env = MorphEnv(morphology, design, render_mode="rgb_array")
    try:
        env.reset(seed=0)
        image = env.render()
    finally:
        env.close()
    fig, ax = plt.subplots(figsize=(WIDTH / 100, HEIGHT / 100 + 0.5), dpi=100)
    ax.imshow(image)
    ax.set_axis_off()
    values = ", ".join(f"{v:.2f}" for v in env.design)
    ax.set_title(f"{morphology.family} / {morphology.id} ({morphology.dof} DoF)\ndesign [{values}]", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def ffmpeg_executable() -> str | None:
    """An ffmpeg program to encode MP4: `ffmpeg` on PATH, else the one the imageio-ffmpeg wheel
    ships (`pip install 'sgmorph[video]'`); None when there is neither."""
    found = shutil.which("ffmpeg")
    if found:
        return found
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    return imageio_ffmpeg.get_ffmpeg_exe()


def video_path(path: str | Path) -> Path:
    """`path` if a film can be written there (a .gif, or a .mp4 with an encoder present);
    checked before long work so that a typo fails at once."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: is a folder; give a file name")
    suffix = path.suffix.lower()
    if suffix not in VIDEO_FORMATS:
        raise OutputError(f"{path}: a film's file name must end in .gif or .mp4")
    if suffix == ".mp4" and ffmpeg_executable() is None:
        raise VideoError(f"{path}: writing .mp4 needs ffmpeg (on PATH, or pip install 'sgmorph[video]'); "
                         "a .gif needs nothing more")
    return path


def stored_episode(store: Store, episode_id: str) -> tuple[Morphology, dict[str, Any], np.ndarray, np.ndarray]:
    """An episode's morphology, its episodes row, its observations [T + 1, 5 + 2N] (every step's
    and the last next observation) and the torso's x position at each [T + 1]."""
    rows = store.query(f"SELECT * FROM episodes WHERE episode_id = {sql_str(episode_id)}")
    if not rows:
        raise VideoError(f"no episode {episode_id!r} in the store {store.root}")
    row = rows[0]
    morphology = find_family(row["family"], store).morphology(row["morphology"])
    steps = store.query(
        'SELECT "observation.global" AS g, "observation.nodes" AS n, "next.observation.global" AS ng, '
        f'"next.observation.nodes" AS nn FROM steps WHERE episode_id = {sql_str(episode_id)} ORDER BY frame_index'
    )
    flat = [np.concatenate([s["g"], np.ravel(s["n"])]) for s in steps]
    flat.append(np.concatenate([steps[-1]["ng"], np.ravel(steps[-1]["nn"])]))
    obs = np.asarray(flat, dtype=np.float64)
    velocity = obs[:, 1] / LINEAR_VELOCITY_SCALE  # the torso's x-velocity at each state
    x = np.concatenate([[0.0], np.cumsum((velocity[:-1] + velocity[1:]) / 2 * CONTROL_DT)])  # trapezoid rule
    return morphology, row, obs, x


def _caption(image: np.ndarray, text: str) -> np.ndarray:
    """The image with one line of text in its top-left corner."""
    from PIL import Image, ImageDraw, ImageFont

    picture = Image.fromarray(image)
    draw = ImageDraw.Draw(picture)
    font = ImageFont.load_default(size=max(11, image.shape[0] // 28))
    draw.text((8, 6), text, fill=(20, 20, 20), font=font)
    return np.asarray(picture)


def episode_frames(store: Store, episode_id: str, stride: int, size: tuple[int, int] = (WIDTH, HEIGHT),
                   progress: Callable[[int, int], None] | None = None) -> Iterator[np.ndarray]:
    """RGB frames (height, width, 3) of every `stride`-th state of a stored episode (and its
    last), from a side-on camera that follows the torso at the scale of the start pose. The
    episode is read at once (VideoError if there is none); the frames are drawn as they are taken."""
    morphology, row, obs, x = stored_episode(store, episode_id)
    picks = list(range(0, len(obs), stride))
    if picks[-1] != len(obs) - 1:
        picks.append(len(obs) - 1)
    return _draw(morphology, row["design"], episode_id, obs, x, picks, size, progress)


def _draw(morphology: Morphology, design: Sequence[float], episode_id: str, obs: np.ndarray, x: np.ndarray,
          picks: list[int], size: tuple[int, int], progress: Callable[[int, int], None] | None) -> Iterator[np.ndarray]:
    width, height = size
    env = MorphEnv(morphology, design, render_mode="rgb_array")
    try:
        env.place(obs[0], 0.0)
        start = env.framing(width / height, margin=1.6)
        for k, t in enumerate(picks):
            env.place(obs[t], x[t])
            image = env.picture(Framing(x[t], start.z, start.half_height), width, height)
            caption = (f"{morphology.family}/{morphology.id}  {episode_id}  "
                       f"t {t * CONTROL_DT:5.2f} s  x {x[t]:+.2f} m  step {t}/{len(obs) - 1}")
            yield _caption(image, caption)
            if progress is not None:
                progress(k + 1, len(picks))
    finally:
        env.close()


def _write_gif(tmp: Path, frames: Iterator[np.ndarray], seconds_per_frame: float) -> None:
    from PIL import Image

    pictures = [Image.fromarray(f) for f in frames]
    pictures[0].save(tmp, format="GIF", save_all=True, append_images=pictures[1:],
                     duration=round(seconds_per_frame * 1000), loop=0, optimize=True)


def _write_mp4(tmp: Path, frames: Iterator[np.ndarray], seconds_per_frame: float) -> None:
    """Encode with H.264, the frames streamed to ffmpeg's standard input as they are drawn."""
    first = next(frames)
    height, width = first.shape[:2]
    command = [ffmpeg_executable() or "ffmpeg", "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
               "-s", f"{width}x{height}", "-r", f"{1 / seconds_per_frame:.4f}", "-i", "-",
               "-c:v", "libx264", "-pix_fmt", "yuv420p", "-f", "mp4", str(tmp)]
    with tempfile.TemporaryFile() as log:
        encoder = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=log)
        assert encoder.stdin is not None
        try:
            for frame in itertools.chain([first], frames):
                encoder.stdin.write(frame.tobytes())
        except BrokenPipeError:
            pass  # ffmpeg stopped early: its exit status and message say why
        finally:
            encoder.stdin.close()
            code = encoder.wait()
        if code != 0:
            log.seek(0)
            detail = log.read().decode(errors="replace").strip().splitlines()
            raise VideoError(f"ffmpeg could not encode the film: {detail[-1] if detail else f'exit {code}'}")


def film_episode(store: Store, episode_id: str, path: str | Path,
                 progress: Callable[[int, int], None] | None = None) -> Path:
    """Write a GIF or MP4 (by the suffix of `path`) of a stored episode, playing in real time;
    returns the path. `progress(frame, frames)` is called after each frame is drawn."""
    path = video_path(path)
    suffix = path.suffix.lower()
    stride = VIDEO_FORMATS[suffix]
    size = GIF_SIZE if suffix == ".gif" else (WIDTH, HEIGHT)
    frames = episode_frames(store, episode_id, stride, size, progress)
    writer = _write_gif if suffix == ".gif" else _write_mp4
    return write_atomic(path, lambda tmp: writer(tmp, frames, stride * CONTROL_DT))
