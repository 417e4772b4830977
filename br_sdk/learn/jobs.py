"""Job files (pydantic-validated YAML): ``br-sdk pretrain --job FILE`` and ``br-sdk adapt NAME --job FILE``."""
from __future__ import annotations

from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from br_sdk.core.device import DeviceError, check_device
from br_sdk.core.errors import BrSdkError


class JobError(BrSdkError):
    """A job file is invalid."""


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid")


class DataSpec(_M):
    """Training data. Everything is generated or read locally; nothing is downloaded."""

    generated_minutes: float = Field(20.0, ge=0, description="minutes of built-in generated human motion")
    generated_seed: int = 0
    robot_space_minutes: float = Field(5.0, ge=0, description="minutes of smooth random in-limit trajectories of "
                                                              "the robot itself, its FK keypoints as the input")
    robot_space_spread: float = Field(0.6, gt=0, le=1, description="robot-space joints are drawn in nominal ± "
                                                                   "spread · (limit − nominal)")
    robot_space_key_s: tuple[float, float] = Field((0.4, 1.2), description="seconds between robot-space "
                                                                           "keyframes (min, max)")
    robot_space_tilt_deg: float = Field(6.0, ge=0, le=60, description="amplitude of the robot-space root's "
                                                                     "roll and pitch (deg)")
    paths: list[str] = Field(default_factory=list, description="user motion files or folders (.bvh, .npz)")
    proportion_copies: int = Field(1, ge=0, description="copies of every clip performed by a body of random "
                                                        "proportions (see training.data.augment_proportions)")
    proportion_sigma: float = Field(0.12, ge=0, description="log-std of the per-link length factors")
    direction_sigma_deg: float = Field(0.0, ge=0, description="std (deg) of a constant per-link rotation in the "
                                                              "augmented copies (keypoint-semantics variation)")
    trunk_fraction_range: tuple[float, float] | None = Field(
        None, description="augmented copies: the torso keypoint moved to a random fraction in [lo, hi] of the "
                          "pelvis → shoulder-midpoint axis (skeletons put their chest joint at 0.55–0.9)")
    shoulder_elevation_deg: float = Field(0.0, ge=0, le=45, description="augmented copies: both shoulders turned "
                                                                        "up or down by up to this angle about the "
                                                                        "trunk's forward axis")
    distal_sigma_deg: float = Field(0.0, ge=0, le=60, description="augmented human copies: hand and foot links "
                                                                  "turned by a per-clip offset and a slow bend, "
                                                                  "each ~ N(0, σ²) deg per axis "
                                                                  "(training.data.distal_rotations)")
    ik_labels: bool = Field(False, description="label the generated human clips with the IK oracle's joint angles "
                                               "and root orientation for the robot (the label loss)")
    teacher: str | None = Field(None, description="label the human clips with this decoder's output (joint angles "
                                                  "and root orientation, its keyframe stage included) for the "
                                                  "label loss: a robot name (its installed or shipped decoder) "
                                                  "or a bundle path relative to the job file; distils a larger "
                                                  "decoder into this job's model. Excludes ik_labels")
    label_post_stages: bool = Field(False, description="with ik_labels or teacher: the labeller's solution goes "
                                                       "through the post stages br_sdk.retarget runs by default "
                                                       "(planted feet, clearance) before it labels the clip, so the "
                                                       "decoder learns output those stages leave nearly as it is")
    targets: Literal["conformed", "paper"] = Field("conformed", description="the target convention the decoder is "
                                                   "trained for (br_sdk.human.alignment.TARGET_CONVENTIONS)")
    heldout_minutes: float = Field(2.0, ge=0, description="held-out generated motion for metrics.json")
    heldout_seed: int = 1000

    @model_validator(mode="after")
    def _one_labeller(self) -> DataSpec:
        if self.ik_labels and self.teacher:
            raise ValueError("ik_labels and teacher both label the human clips: keep one")
        return self


class TrainSpec(_M):
    steps: int = Field(3000, gt=0)
    batch: int = Field(48, gt=0, description="windows per step (per process under torchrun)")
    window: int = Field(40, ge=4, description="frames per window that carry loss (context frames are added)")
    lr: float = Field(1e-3, gt=0)
    warmup: int = Field(100, ge=0)
    weight_decay: float = Field(0.0, ge=0)
    checkpoint_every: int = Field(250, gt=0)
    threads: int = Field(0, ge=0, description="torch CPU threads (0 = torch default)")
    time_limit_min: float | None = Field(None, gt=0, description="stop early (and save) after this many minutes")
    contact_windows: int | None = Field(None, gt=0, description="windows of each batch the contact terms are "
                                                                "computed on (None = all): their FK over every "
                                                                "collision proxy costs ~5x a step's other work")


class LossWeights(_M):
    geo: float = 1.0
    dir: float = 0.1
    trans: float = 0.5
    ori: float = 0.05
    temp: float = 0.2
    lim: float = 10.0
    world: float = 0.5
    label: float = 1.0
    label_root: float = Field(0.0, ge=0, description="Smooth-L1 (m) of the root position against its label, on "
                                                     "labelled frames that carry one (robot-space clips, IK labels)")
    # contact terms (br_sdk.nets.losses.contact_losses): 0 = not computed, the shipped recipes' setting
    ground: float = Field(0.0, ge=0, description="every collision geom's lowest point above the floor (m)")
    limbs: float = Field(0.0, ge=0, description="the clearance stage's pairs apart (fitted capsules, m)")
    sole_flat: float = Field(0.0, ge=0, description="support soles flat: 1 − cos(tilt) on support frames")
    sole_slip: float = Field(0.0, ge=0, description="support soles still: their centre's horizontal step (m)")


class ModelSpec(_M):
    hidden: int = 256
    head_hidden: int = 256
    dilations: list[int] = Field(default_factory=lambda: [1, 2, 4])
    kernel: int = 3
    causal: bool = False
    visual_features: int = 0


class Job(_M):
    """One job: pretrain the shared model on a robot, adapt a new robot's branches on the frozen shared model, or
    distil a robot's decoder into a smaller model of its own (``distill``: every layer trains from scratch, as in
    pretraining, on the human clips labelled by ``data.teacher``; the result is the robot's *distilled* decoder,
    :data:`br_sdk.retargeting.decoder.VARIANTS`)."""

    kind: Literal["pretrain", "adapt", "distill"]
    robot: str
    seed: int = 0
    out: str = Field(description="run directory (relative to the job file)")
    init: str | None = Field(None, description="adapt: the shared model (.safetensors); default the shipped one")
    corrections: int | None = Field(None, ge=0, le=4, description="learned correction passes of the robot head "
                                                                  "(model.Corrector); null = the shared model's")
    correction_gradient: bool = Field(False, description="train through the correction passes' residual input as "
                                                         "well (model.decode_robot): the first pass learns to be "
                                                         "correctable; one more FK backward per step")
    canonical_body: bool | None = Field(None, description="the encoder observes the motion retargeted to one "
                                                          "canonical body (features.model_input); null = the "
                                                          "shared model's")
    device: str = Field("auto", description="where training runs: auto (a CUDA GPU when present, else the CPU), "
                                            "cpu, cuda or cuda:N; under torchrun each rank takes the GPU LOCAL_RANK "
                                            "(br_sdk.core.device)")
    model: ModelSpec = Field(default_factory=ModelSpec)
    data: DataSpec = Field(default_factory=DataSpec)
    train: TrainSpec = Field(default_factory=TrainSpec)
    losses: LossWeights = Field(default_factory=LossWeights)
    keypoint_weights: dict[str, float] = Field(
        default_factory=lambda: {"left_hand": 2.0, "right_hand": 2.0, "left_foot": 2.0, "right_foot": 2.0,
                                 "left_wrist": 1.5, "right_wrist": 1.5, "left_ankle": 1.5, "right_ankle": 1.5})

    _file: Path | None = None

    @model_validator(mode="after")
    def _distill_has_teacher(self) -> Job:
        if self.kind == "distill" and not self.data.teacher:
            raise ValueError("a distill job learns from data.teacher: give it (e.g. the robot's name)")
        return self

    @field_validator("device")
    @classmethod
    def _device(cls, v: str) -> str:
        try:
            return check_device(v, field="device")
        except DeviceError as e:
            raise ValueError(f"{e.problem} ({e.fix})") from None

    def resolve(self, p: str) -> Path:
        """A path in the job, relative to the job file's folder."""
        q = Path(p).expanduser()
        return q if q.is_absolute() or self._file is None else (self._file.parent / q)

    @property
    def out_dir(self) -> Path:
        return self.resolve(self.out)

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False)


def load_job(path: str | Path) -> Job:
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise JobError("no such job file", file=path, fix="give a job YAML (templates/jobs/ has examples)") from None
    except yaml.YAMLError as e:
        raise JobError(f"not valid YAML ({e})", file=path, fix="correct the YAML syntax") from None
    try:
        job = Job.model_validate(data)
    except ValidationError as e:
        err = e.errors()[0]
        raise JobError(err["msg"], file=path, field=".".join(map(str, err["loc"])),
                       fix="see templates/jobs/ for a valid job") from None
    job._file = path.resolve()
    return job


def job_from_dict(data: dict, base: Path | None = None) -> Job:
    job = Job.model_validate(data)
    job._file = (base / "job.yaml").resolve() if base else None
    return job
