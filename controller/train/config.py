"""What a training run is: its stages (RFC mode, samples, guide-force, exploration and
learning-rate ramps, parsed from ``--stages``) and its hyperparameters (``TrainConfig``)."""
from __future__ import annotations

from dataclasses import dataclass, field

from controller.checkpoint import CheckpointError, drop_removed
from controller.sim.env import EnvConfig
from controller.sim.rewards import RewardWeights
from controller.sim.rfc import check_mode


def _check_optional_ramp(name: str, start: float | None, end: float | None, valid, bounds: str) -> None:
    """A ramp a stage may leave unset: both ends or neither, each inside its bounds."""
    if (start is None) != (end is None):
        raise ValueError(f"a stage's {name} needs both its start and end (or neither)")
    for a in (start, end):
        if a is not None and not valid(a):
            raise ValueError(f"{bounds}, got {a}")


@dataclass
class Stage:
    rfc: str                  # residual forces in this stage
    samples: int              # environment steps it runs for
    assist_start: float = 0.0  # guide-force strength at the stage's start (controller.sim.assist)
    assist_end: float = 0.0    # ... and at its end, linear in between
    log_std_start: float | None = None  # the policy's fixed action log-std at the stage's start; None: keep it
    log_std_end: float | None = None    # ... and at its end, linear in between
    lr_start: float | None = None       # the policy's Adam step at the stage's start; None: TrainConfig.policy_lr
    lr_end: float | None = None         # ... and at its end, linear in between
    rfck_start: float | None = None     # the residual term's sharpness k_rfc at the stage's start; None: TrainConfig.k_rfc
    rfck_end: float | None = None       # ... and at its end, linear in between

    def __post_init__(self) -> None:
        check_mode(self.rfc)
        if self.samples <= 0:
            raise ValueError(f"a stage needs a positive sample budget, got {self.samples}")
        for a in (self.assist_start, self.assist_end):
            if not 0.0 <= a <= 1.0:
                raise ValueError(f"assist strengths are in [0, 1], got {a}")
        _check_optional_ramp("log-std", self.log_std_start, self.log_std_end,
                             lambda a: -7.0 <= a <= 1.0, "action log-stds are in [-7, 1]")
        _check_optional_ramp("learning rate", self.lr_start, self.lr_end,
                             lambda a: 0.0 <= a <= 1e-2,
                             "policy learning rates are in [0, 1e-2] (0: only the value function learns)")
        _check_optional_ramp("residual sharpness", self.rfck_start, self.rfck_end,
                             lambda a: 0.0 <= a <= 1e3, "residual sharpnesses k_rfc are in [0, 1000]")

    def _at(self, done: int, start: float, end: float) -> float:
        f = min(max(done / self.samples, 0.0), 1.0)
        return start + (end - start) * f

    def assist(self, done: int) -> float:
        """The guide-force strength after ``done`` of the stage's samples."""
        return self._at(done, self.assist_start, self.assist_end)

    def log_std(self, done: int) -> float | None:
        """The policy's fixed action log-std after ``done`` of the stage's samples (None: the
        stage leaves it as it is): lowering it late trades exploration for precise tracking."""
        return self._optional_at(done, self.log_std_start, self.log_std_end, None)

    def policy_lr(self, done: int, default: float) -> float:
        """The policy's Adam step after ``done`` of the stage's samples (``default``, the
        run's ``policy_lr``, where the stage sets none): a late, smaller step polishes a
        policy whose updates stop at the KL limit after one epoch."""
        return self._optional_at(done, self.lr_start, self.lr_end, default)

    def k_rfc(self, done: int, default: float) -> float:
        """The sharpness of the reward's residual-force term, exp(-k_rfc ||e||^2) with e the
        residual magnitudes in body weights, after ``done`` of the stage's samples
        (``default``, the run's ``k_rfc``, where the stage sets none): raising it over a stage
        charges the help the controller takes more and more (a residual penalty schedule)."""
        return self._optional_at(done, self.rfck_start, self.rfck_end, default)

    def _optional_at(self, done: int, start: float | None, end: float | None, default):
        """A ramp the stage may leave unset (``default`` then)."""
        return default if start is None else self._at(done, start, end)


def _ramp(text: str, part: str) -> tuple[float, float]:
    a, _, b = text.partition(">")
    try:
        return float(a), float(b) if b else float(a)
    except ValueError:
        raise ValueError(f"expected a number or START>END in stage {part!r}, got {text!r}") from None


def parse_stages(text: str) -> list[Stage]:
    """``"foot:2e6:1>0,foot:8e6"`` -> RFC-Foot for 2e6 samples with guide forces annealed
    from 1 to 0, then 8e6 samples without; ``MODE:SAMPLES[:A]`` holds the strength at A.
    ``"relay:2e6:logstd=-2.3>-2.9"``: the policy's fixed action log-std lowered from -2.3 to
    -2.9 over the stage; ``lr=1e-4>2e-5``: the policy's Adam step lowered over the stage;
    ``lr=0``: the policy holds still while the value function learns (a warm-up for ``--init``,
    whose value function starts afresh); ``rfck=1>10``: the reward's residual-force term
    sharpened from k_rfc 1 to 10 over the stage (a field is ``assist=``, ``logstd=``, ``lr=``,
    ``rfck=`` or a bare assist)."""
    out = []
    for part in text.split(","):
        fields = part.strip().split(":")
        if len(fields) < 2:
            raise ValueError(f"a stage is MODE:SAMPLES[:ASSIST[>END]][:logstd=|lr=A[>B]], got {part!r}")
        ramps = {"assist": (0.0, 0.0), "logstd": (None, None), "lr": (None, None),
                 "rfck": (None, None)}
        for extra in fields[2:]:
            key, eq, value = extra.partition("=")
            key, value = (key, value) if eq else ("assist", extra)
            if key not in ramps:
                raise ValueError(f"unknown stage field {key!r} in {part!r} "
                                 "(expected assist=, logstd=, lr= or rfck=)")
            ramps[key] = _ramp(value, part)
        out.append(Stage(fields[0], int(float(fields[1])), *ramps["assist"], *ramps["logstd"],
                         *ramps["lr"], *ramps["rfck"]))
    return out


@dataclass
class TrainConfig:
    out: str = "runs/controller"              # run directory: TensorBoard logs, checkpoint.pt
    motions: list[str] = field(default_factory=list)  # motion paths; empty: ../shared, else built-in
    mirrored: bool = True                     # add left-right mirrored copies of every clip
    include_scene: bool = False               # train on scene clips too (controller.motion.scene)
    clean_contacts: bool = False              # train on the cleaned references (ImportOptions)
    stages: str = "all:1e6,foot:9e6"          # curriculum: RFC mode and samples per stage
    n_workers: int = 2                        # sampling processes (or Dask tasks)
    scheduler: str | None = None              # Dask scheduler address; None: local processes
    envs_per_worker: int = 16                 # environments stepped together per worker
    steps_per_env: int = 256                  # steps per environment per iteration
    window: int = 300                         # most frames per episode
    takeoff_start: float = 0.0                # episodes started shortly before a take-off
    takeoff_lead: int = 15                    # ... at most this many frames before it
    w_rfc: float = 0.1                        # weight of the reward's residual-force term
    k_rfc: float = 1.0                        # its sharpness: exp(-k_rfc ||e||^2), e in body weights
    substeps: int = 6                         # physics steps per control step
    velocity_feedforward: bool = True         # servos damp towards the reference's joint velocity
    gamma: float = 0.95                       # discount
    lam: float = 0.95                         # GAE lambda
    clip: float = 0.2                         # PPO ratio clip
    epochs: int = 5                           # passes over each batch
    minibatch: int = 2048                     # samples per gradient step
    policy_lr: float = 1e-4                   # Adam step of the policy
    value_lr: float = 3e-4                    # Adam step of the value function
    max_grad_norm: float = 1.0                # gradient clipping
    target_kl: float = 0.05                   # stop an update's epochs past this KL
    hidden: list[int] = field(default_factory=lambda: [1024, 512])  # MLP widths
    log_std: float = -2.3                     # fixed action log-std
    hard_negative_prob: float = 0.5           # clips drawn by hard negatives, else by base weight
    boost_categories: list[str] = field(default_factory=list)  # categories drawn more often ...
    boost: float = 1.0                        # ... by this factor in the base (non-hard) draw
    tau: float = 0.1                          # temperature of exp(-s/tau)
    ewma_alpha: float = 0.05                  # EWMA rate of each clip's success
    history: int = 50                         # outcomes kept per clip
    new_design_prob: float = 0.25             # episodes that build a new body
    design_mix: list[float] = field(default_factory=lambda: [0.2, 0.3, 0.3, 0.2])  # base/near/shape/far
    checkpoint_minutes: float = 5.0           # how often checkpoint.pt is written
    seed: int = 0
    torch_threads: int = 2                    # threads of the PPO update

    @classmethod
    def from_dict(cls, values: dict, *, source: str) -> "TrainConfig":
        """The config a training state recorded (``asdict`` form) in ``source``: runs from before
        the velocity feed-forward existed trained without it, and runs from before scene clips
        were set apart trained on them; removed settings at their old defaults are dropped; one
        set otherwise, or stages this code cannot run, raise a ``CheckpointError`` naming the
        field and value."""
        values = drop_removed({"velocity_feedforward": False, "include_scene": True, **values},
                              source=source, where="config")
        config = cls(**values)
        try:
            config.stage_list()
        except ValueError as e:
            raise CheckpointError(f"{source}: config.stages = {config.stages!r}: {e}") from None
        return config

    def stage_list(self) -> list[Stage]:
        return parse_stages(self.stages)

    def env_config(self, rfc: str, *, k_rfc: float | None = None) -> EnvConfig:
        """The training environment of an ``rfc`` stage; ``k_rfc``: the stage's residual
        sharpness now (default the run's)."""
        weights = RewardWeights(w_rfc=self.w_rfc, k_rfc=self.k_rfc if k_rfc is None else k_rfc)
        return EnvConfig(rfc=rfc, substeps=self.substeps, window=self.window,
                         velocity_feedforward=self.velocity_feedforward,
                         takeoff_start=self.takeoff_start, takeoff_lead=self.takeoff_lead,
                         weights=weights)
