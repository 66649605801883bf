"""Type stubs of the vidm package (the native module vidm._vidm)."""

import os
from typing import Literal, Optional, Sequence, TypedDict, Union, final

import numpy as np
import numpy.typing as npt

__all__ = [
    "Factored", "Factorizer", "Stream", "VidmError", "__version__", "adapter_info", "bundled_example", "default_settings", "read_manifest",
]

__version__: str

_Path = Union[str, os.PathLike[str]]
_U8 = npt.NDArray[np.uint8]
_Mask = Union[npt.NDArray[np.uint8], npt.NDArray[np.bool_]]
_Encoding = Literal["rgb8", "bgr8", "rgba8", "RGB8", "BGR8", "RGBA8"]

class VidmError(Exception):
    """A failure of the engine: weights or config unreadable, no adapter, a GPU error.

    Bad arguments and inputs (dtype, shape, C order, lengths, sizes, target, fps) raise ValueError
    instead; messages name settings as Python spells them (steps=0)."""

class _Timings(TypedDict):
    """Per-stage wall-clock milliseconds of one call (0 for a stage that did not run)."""

    preprocess: float
    segment: float
    encode: float
    sample: float
    decode: float

class _ClipFailure(TypedDict):
    clip: str
    line: int
    error: str

class _BatchSummary(TypedDict):
    done: list[str]
    skipped: list[str]
    failed: list[_ClipFailure]
    frames: int

class _ManifestClip(TypedDict):
    line: int
    frames: str
    masks: Optional[str]
    name: str

class _Segmenter(TypedDict):
    weights: str
    seg_size: int
    agent_class: list[int]

class _Tuned(TypedDict):
    """What a build's tuning phase did: shapes timed, already in the table, past the budget."""

    measured: int
    known: int
    skipped: int
    spent_s: float
    saved: Optional[str]

class _Built(TypedDict):
    """What building a factorizer took, in milliseconds."""

    total_ms: float
    warm_up_ms: float
    tuned: Optional[_Tuned]
    schedule_table: str

class _Settings(TypedDict):
    """A factorizer's settings by their Python names (steps and eta None for the temporal baseline)."""

    inpainter: str
    weights: Optional[str]
    config: Optional[str]
    adapter: Optional[str]
    precision: str
    steps: Optional[int]
    eta: Optional[float]
    seed: int
    batch: int
    size: int
    dilation: int
    dot_radius: int
    dot_colour: list[int]
    full_frame: bool
    fps: float
    segmenter: Optional[_Segmenter]

@final
class Factored:
    """One frame's factorization at the model's size (h = w = Factorizer.image_size).

    Every array is new and owned by this result (writable; nothing else refers to it)."""

    @property
    def raw(self) -> _U8:
        """The frame as the inpainter saw it (centre-cropped and resized, or whole with full_frame), uint8 [h, w, 3] RGB."""
    @property
    def env(self) -> _U8:
        """I_env: the frame with the agent inpainted away, uint8 [h, w, 3]."""
    @property
    def agent(self) -> _U8:
        """I_agent: the agent's pixels on black, uint8 [h, w, 3]; its alpha is `alpha`."""
    @property
    def alpha(self) -> _U8:
        """I_agent's alpha, uint8 [h, w]: 255 on the agent, 0 elsewhere."""
    @property
    def mask(self) -> _U8:
        """M_agent, the dilated mask that was inpainted, uint8 [h, w]: 255 = agent."""
    @property
    def abstraction(self) -> _U8:
        """The agent-agnostic abstraction: env with a dot (dot_radius, dot_colour) at the agent's top-most point, uint8 [h, w, 3]."""
    @property
    def point(self) -> Optional[tuple[int, int]]:
        """The agent's top-most point (x, y): its first mask row, the median column there; None when the mask is empty."""
    @property
    def frame(self) -> int:
        """This frame's index in its clip or stream."""
    @property
    def order(self) -> list[int]:
        """The sample's frame indices: the context frames oldest first, then this frame."""
    @property
    def encoded_frames(self) -> int:
        """Frames the VQ encoder ran on in the call that made this result."""
    @property
    def schedule_table(self) -> str:
        """The schedule table the call's programs were recorded with: "defaults", or the id `vidm info` prints."""
    @property
    def timings(self) -> _Timings:
        """Per-stage milliseconds of the call that made this result (a clip's results share the whole call's)."""

@final
class Factorizer:
    """A loaded model (weights uploaded, GPU programs recorded) and its settings.

    Loading is slow: make one and reuse it; every call reuses the uploaded weights and recorded
    programs. It may be shared between threads: its calls (and its streams' pushes) run one at a
    time, each with the GIL released. The construction itself releases the GIL too.

    Every keyword left None takes the library's default (`vidm.default_settings()` lists them).

    weights: VIDM weights (the authors' .ckpt or a safetensors state dict); None: the bundled tiny
        example model (random weights, 64x64 frames: for trying the API, not for results).
    config: the model's YAML config; None: embedded in the weights, else the built-in (the bundled
        model's own when weights is None).
    inpainter: "vidm", "temporal" (the weight-free baseline; weights must then be None) or "ldm"
        (the single-frame LDM baseline: weights and config are inpainting_big's).
    segmenter: a torchvision DeepLabV3 state dict (.pth); calls then take masks=None and segment the
        frames with it, masks given as well being a ValueError (agent_class: its agent class or
        classes, default 1 of a 2-class model, 15 = person of a 21-class one; seg_size: its resize of
        the shorter side).
    adapter: adapter name substring (None: $VIDM_ADAPTER, else the best adapter).
    precision: "f32", or "f16" (needs SHADER_F16).
    steps, eta, seed: DDIM sampling, as `vidm factor --steps --eta --seed`; steps and eta None: the
        model's own (VIDM 200 steps at eta 1, LDM 50 at eta 0).
    batch: targets sampled together; size: frame side of the temporal and LDM baselines; dilation,
        dot_radius, dot_colour (default [0, 255, 0]), full_frame: as `vidm factor --dilation
        --dot-radius --dot-colour --full-frame`.
    schedules: how kernel schedules are picked, as `vidm factor --schedules`: None ($VIDM_SCHEDULE,
        else "cached": the table `vidm tune` wrote for this adapter, else each family's default),
        "default", "tune" or "tune:SECONDS" (time them now, at construction, and save the table),
        or "family=schedule,...". Calls never time anything, and every schedule gives the same bytes.

    Raises ValueError for a bad setting, VidmError when the weights, config or adapter fail.
    """

    def __new__(
        cls,
        weights: Optional[_Path] = None,
        config: Optional[_Path] = None,
        inpainter: Optional[Literal["vidm", "temporal", "ldm"]] = None,
        segmenter: Optional[_Path] = None,
        adapter: Optional[str] = None,
        precision: Optional[Literal["f32", "f16"]] = None,
        steps: Optional[int] = None,
        eta: Optional[float] = None,
        seed: Optional[int] = None,
        agent_class: Union[int, Sequence[int], None] = None,
        seg_size: Optional[int] = None,
        *,
        batch: Optional[int] = None,
        size: Optional[int] = None,
        dilation: Optional[int] = None,
        dot_radius: Optional[int] = None,
        dot_colour: Optional[Sequence[int]] = None,
        full_frame: Optional[bool] = None,
        schedules: Optional[str] = None,
    ) -> Factorizer: ...
    @property
    def built(self) -> _Built:
        """What building it took: total_ms, warm_up_ms (compiling the calls' programs) and tuned."""
    @property
    def image_size(self) -> int:
        """The model's frame side in pixels: every result plane is image_size x image_size."""
    @property
    def frames_per_sample(self) -> int:
        """Frames per sample: the context frames plus the target (4 for VIDM)."""
    @property
    def settings(self) -> _Settings:
        """The library's settings it was built from, steps and eta resolved (see default_settings)."""
    def factorize(
        self, frames: _U8, masks: Optional[_Mask] = None, target: int = -1, *, fps: Optional[float] = None, encoding: _Encoding = "rgb8"
    ) -> Factored:
        """Factorizes frame `target` (negative counts from the end) of a clip.

        frames: uint8 [T, H, W, 3] RGB (BGR with encoding="bgr8"; [T, H, W, 4] RGBA with
        encoding="rgba8"), C-contiguous, any size; masks: uint8 [T, H, W] (> 10 = agent,
        as mask PNGs) or bool (True = agent) of the frames' size, or None to segment the frames
        (needs `segmenter`). Both are copied once; the GIL is released while it computes. The
        context frames are chosen as `vidm factor` chooses them: a clip of exactly
        frames_per_sample frames is one sample, a longer one a video at `fps`.
        """
    def factorize_batch(
        self, manifest: _Path, out: _Path, *, lines: Optional[Sequence[int]] = None, fps: Optional[float] = None
    ) -> _BatchSummary:
        """Factorizes the clips of `manifest` on `lines` (None: every clip) into out/<name>/, as `vidm batch` does.

        The same files (env/, agent/, mask/, grid/, points.csv), each written atomically; a clip
        whose points.csv exists is skipped; a clip that fails is reported and the others run. fps:
        in place of each clip's own (a frame folder's is 30). The GIL is released while it runs."""
    def factorize_clip(
        self, frames: _U8, masks: Optional[_Mask] = None, *, fps: Optional[float] = None, encoding: _Encoding = "rgb8"
    ) -> list[Factored]:
        """Factorizes every frame of a clip, as `vidm factor` does (batched; each frame encoded once).

        Arguments as `factorize`; the results are in frame order and share the call's timings."""

@final
class Stream:
    """A live video at `fps` frames per second on a factorizer (a robot's camera).

    Each pushed frame is factorized with context frames round(0.72 s * fps) frames apart going back
    from it; a ring buffer keeps the last (frames_per_sample - 1) * gap + 1 frames, so memory stays
    bounded. The stream shares its factorizer: the factorizer stays usable (its calls and the
    stream's pushes take turns), and a stream may be pushed from any thread (pushes run in turn).
    """

    def __new__(cls, factorizer: Factorizer, fps: Optional[float] = None) -> Stream: ...
    def push(self, frame: _U8, mask: Optional[_Mask] = None, *, encoding: _Encoding = "rgb8") -> Factored:
        """Adds the next frame (uint8 [H, W, 3] RGB, or as `encoding` says) and its mask (uint8 or bool [H, W], or None to
        segment it) and factorizes it. Copied once; the GIL is released while it computes; the
        result's timings are this push's."""
    @property
    def frames_seen(self) -> int:
        """Frames pushed so far."""
    @property
    def gap(self) -> int:
        """Frames between context frames."""
    @property
    def capacity(self) -> int:
        """The most frames the ring buffer holds."""

class _Limits(TypedDict):
    max_buffer_size: int
    max_storage_buffer_binding_size: int
    max_uniform_buffer_binding_size: int
    max_storage_buffers_per_shader_stage: int
    max_compute_workgroup_storage_size: int
    max_compute_invocations_per_workgroup: int
    max_compute_workgroups_per_dimension: int

class _AdapterInfo(TypedDict):
    adapter: str
    backend: str
    device_type: str
    driver: str
    driver_info: str
    vendor: int
    device: int
    shader_f16: bool
    timestamp_query: bool
    limits: _Limits
    schedule_cache: Optional[str]
    """The file of this adapter's schedule table (`vidm tune` writes it); None without a cache folder."""

def adapter_info(adapter: Optional[str] = None) -> _AdapterInfo:
    """What `vidm info` prints about the adapter the engine would use, as a dict.

    adapter: a name substring (None: $VIDM_ADAPTER, else the best adapter). Raises VidmError when no adapter matches."""

class _BundledExample(TypedDict):
    weights: str
    config: str
    frames: str
    masks: str

def bundled_example() -> _BundledExample:
    """The bundled tiny example's files (unpacked into the cache folder on first use): its weights,
    config, and the frames and masks folders of its 4-frame clip."""

def default_settings() -> _Settings:
    """The library's default settings, which `vidm factor`, the C ABI's vidm_options_default() and
    Factorizer() all start from (steps and eta as VIDM's own: 200 at eta 1)."""

def read_manifest(manifest: _Path, *, frames_only: bool = False) -> list[_ManifestClip]:
    """The clips of a `vidm batch` manifest (FRAMES MASKS [NAME] lines; frames_only: FRAMES [NAME]
    lines, for a factorizer with a segmenter), with their manifest line numbers."""
