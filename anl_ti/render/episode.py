"""`anl render episode ENV`: record one episode of a method and write it as a sheet, a video or a GIF.

The episode runs through the evaluator's own batch loop (`anl_ti.evaluate.run_batch`)
with the spec's environment, belief updater and the method; an `EpisodeRecorder`
watches every step and keeps what the frames show (`anl_ti.render.frames.StepRecord`).
The likelihood comes from the spec's perception, the belief before the observation
from the spec's filter moved by the action under an uninformative likelihood (which
leaves the prediction as it is), and the belief after is the updater's, as the method
saw it. Episode K with seed S is episode K of `anl eval --seed S` on the same worlds.
"""
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from anl_ti.conventions import FREE, NUM_ORIENTATIONS
from anl_ti.envs.registry import env_spec
from anl_ti.envs.specs import EnvSpec
from anl_ti.errors import AnlError
from anl_ti.evaluate import run_batch
from anl_ti.fileio import atomic_write
from anl_ti.methods.registry import MethodSpec, build_method
from anl_ti.pipeline import Environment
from anl_ti.render.frames import StepRecord, contact_sheet, draw_frame
from anl_ti.runtime import init_taichi

FORMATS = (".png", ".mp4", ".gif")
VIDEO_FPS = 2
VIDEO_CODEC = "mp4v"
GIF_FRAME_MS = 500
PNG_COMPRESSION = 9  # OpenCV's most (its default is fast and large)
PLOTS_EXTRA = "pip install 'anl-ti[plots]'"


def uninformative_likelihood(env: Environment) -> torch.Tensor:
    """(B, 4, H, W) ones on the free cells: a correction by it leaves a belief as it is."""
    free = (env.maps == FREE).to(torch.float32)  # (B, H, W)
    return free.unsqueeze(1).expand(-1, NUM_ORIENTATIONS, -1, -1).contiguous()


class StepDescriber:
    """Makes the `StepRecord` of environment `index` from a step's belief, with a perception and a filter of its own."""

    def __init__(self, spec: EnvSpec, index: int = 0):
        self.perception = spec.make_perception()
        self.filter = spec.make_filter()
        self.index = index
        self.known = None  # the known map of the perception's setting, since the last begin

    def begin(self, env: Environment) -> None:
        self.known = env.known_map(self.perception.setting)
        self.perception.begin(self.known)

    def describe(self, env: Environment, previous_belief: torch.Tensor | None, actions: torch.Tensor | None,
                 observation, belief: torch.Tensor) -> StepRecord:
        blank = uninformative_likelihood(env)
        if actions is None:
            before = self.filter.reset(env, blank)  # the prior
        else:
            before = self.filter.step(previous_belief, actions, blank, env)
        likelihood = self.perception.likelihood(observation, self.known)
        b = self.index
        return StepRecord(
            step=env.step_count,
            action=None if actions is None else int(actions[b]),
            observation=np.asarray(observation[b]).copy(),
            likelihood=likelihood[b].numpy().copy(),
            belief_before=before[b].numpy().copy(),
            belief_after=belief[b].numpy().copy(),
            design=env.maps[b].numpy().copy(),
            true_state=env.true_states()[b].numpy().copy(),
        )


class EpisodeRecorder:
    """A `run_batch` step observer that keeps every step of environment `index`."""

    def __init__(self, spec: EnvSpec, index: int = 0):
        self.describer = StepDescriber(spec, index)
        self.records: list[StepRecord] = []
        self._belief = None  # (B, 4, H, W) a copy of the last belief (the updater may reuse its buffers)

    def __call__(self, env: Environment, actions, observation, belief: torch.Tensor) -> None:
        if actions is None:
            self.describer.begin(env)
            self.records = []
        self.records.append(self.describer.describe(env, self._belief, actions, observation, belief))
        self._belief = belief.clone()


class LiveRenderer:
    """The frame of the current step of a Gymnasium adapter's episodes (`anl_ti.gym.BatchedEpisodes`, env 0)."""

    def __init__(self, episodes):
        self.episodes = episodes
        self.describer = StepDescriber(episodes.spec)
        self.restart()

    def restart(self) -> None:
        self.describer.begin(self.episodes.env)

    def frame(self) -> np.ndarray:
        episodes = self.episodes
        record = self.describer.describe(
            episodes.env, episodes.previous_belief, episodes.last_actions, episodes.observation, episodes.belief)
        return draw_frame(record)


@dataclass(frozen=True)
class EpisodeRequest:
    """Everything `anl render episode ENV` asks for."""

    env: str
    size: int
    episode_length: int
    method: str = "anl"
    checkpoint: str | None = None
    seed: int = 0
    episode: int = 0  # which episode of the shipped test worlds
    env_options: tuple = ()  # (name, value) pairs of the env kind's options (Maze3D: landmarks, textures, perception)


@dataclass(frozen=True)
class RecordedEpisode:
    request: EpisodeRequest
    records: list  # (L + 1,) StepRecord, the reset first
    metrics: dict  # name -> bool at the episode's end


def record_episode(request: EpisodeRequest) -> RecordedEpisode:
    """Run episode `request.episode` of the spec's test worlds with the method, recording every step."""
    init_taichi()
    spec = env_spec(request.env, **dict(request.env_options))
    worlds = spec.test_worlds(request.size)
    if not 0 <= request.episode < len(worlds):
        raise AnlError(f"episode must be between 0 and {len(worlds) - 1}, got {request.episode}")
    method = build_method(MethodSpec(request.method, request.size, request.episode_length, request.checkpoint,
                                     env=request.env, env_options=request.env_options))
    env = spec.make_env(worlds.size, request.episode_length, 1)
    recorder = EpisodeRecorder(spec)
    episode = slice(request.episode, request.episode + 1)
    batch = run_batch(spec, method, env, worlds[episode], np.array([request.episode]), request.seed, None,
                      on_step=recorder)
    return RecordedEpisode(request, recorder.records, {name: bool(flags[0]) for name, flags in batch.metrics.items()})


def _even(frame: np.ndarray) -> np.ndarray:
    """Pad to even sides (what video codecs take)."""
    height, width = frame.shape[:2]
    return np.pad(frame, ((0, height % 2), (0, width % 2), (0, 0)), constant_values=255)


def _png_bytes(picture: np.ndarray) -> bytes:
    ok, encoded = cv2.imencode(".png", cv2.cvtColor(picture, cv2.COLOR_RGB2BGR),
                               [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION])
    if not ok:
        raise AnlError("PNG encoding failed")
    return encoded.tobytes()


def _video_bytes(frames: list[np.ndarray]) -> bytes:
    frames = [_even(frame) for frame in frames]
    height, width = frames[0].shape[:2]
    with tempfile.TemporaryDirectory() as directory:
        path = str(Path(directory) / "episode.mp4")
        writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*VIDEO_CODEC), VIDEO_FPS, (width, height))
        if not writer.isOpened():
            raise AnlError(f"OpenCV cannot write {VIDEO_CODEC} video here")
        for frame in frames:
            writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        writer.release()
        return Path(path).read_bytes()


def check_output(path: str | Path) -> str:
    """The output's format (its suffix), refused if unknown or if a GIF cannot be written here."""
    suffix = Path(path).suffix.lower()
    directory = Path(path).parent
    if not directory.is_dir():
        raise AnlError(f"{path}: directory {directory} does not exist")
    if suffix not in FORMATS:
        raise AnlError(f"{path}: give a .png (contact sheet), .mp4 (video) or .gif (animation) file name")
    if suffix == ".gif":
        try:
            import PIL.Image  # noqa: F401 (comes with the plots extra)
        except ImportError as exc:
            raise AnlError(f"writing a GIF needs Pillow: {PLOTS_EXTRA}") from exc
    return suffix


def write_frames(frames: list[np.ndarray], path: str | Path) -> None:
    """Write RGB frames as a contact sheet (.png), a video (.mp4) or an animation (.gif), atomically."""
    suffix = check_output(path)
    if suffix == ".png":
        data = _png_bytes(contact_sheet(frames))
        atomic_write(path, lambda f: f.write(data))
    elif suffix == ".mp4":
        data = _video_bytes(frames)
        atomic_write(path, lambda f: f.write(data))
    else:
        from PIL import Image

        pictures = [Image.fromarray(frame) for frame in frames]
        atomic_write(path, lambda f: pictures[0].save(
            f, format="GIF", save_all=True, append_images=pictures[1:], duration=GIF_FRAME_MS, loop=0))


def render_episode(request: EpisodeRequest, output: str | Path) -> dict:
    """Record the episode and write it; returns what was written and how the episode ended."""
    check_output(output)
    episode = record_episode(request)
    frames = [draw_frame(record) for record in episode.records]
    write_frames(frames, output)
    last = episode.records[-1]
    return {
        **request.__dict__, "output": str(output), "frames": len(frames),
        "width": frames[0].shape[1], "height": frames[0].shape[0],
        "max_belief": last.max_belief, "entropy": last.entropy, **episode.metrics,
    }
