"""PPO for the universal, body-conditioned imitation controller, readable top to bottom.

Each iteration: workers (``controller.sampler``) roll the current policy out on clips drawn by
hard-negative mining, on bodies drawn from the training design distribution; then clipped-
surrogate PPO epochs update the policy and value function; the observation statistics are
updated last (workers and update saw the same ones). Stages run in order, each with its own RFC
mode and sample budget (a curriculum, e.g. RFC-All then RFC-Foot: the policy's residual-force
head is replaced between stages, everything else carries over). The run directory holds
TensorBoard logs and ``checkpoint.pt``; ``resume=True`` continues exactly where it stopped.
"""
from __future__ import annotations

import copy
import json
import time
from collections import defaultdict, deque
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from bodies.design import Design
from controller.design_sampler import DesignDistribution
from controller.env import BASE_ACTION_DIM, EnvConfig, action_dim
from controller.features import OBS_DIM
from controller.policy import ActorCritic, NetConfig, ObsNormalizer
from controller.rfc import check_mode, rfc_blocks
from controller.sampler import Batch, CollectTask, LibrarySpec, collect_parallel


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
    assist_start: float = 0.0  # guide-force strength at the stage's start (controller.assist)
    assist_end: float = 0.0    # ... and at its end, linear in between
    cap_start: float = 1.0     # rfc footroot: the root wrench's limit (body weights) at the stage's start
    cap_end: float = 1.0       # ... and at its end, linear in between
    log_std_start: float | None = None  # the policy's fixed action log-std at the stage's start; None: keep it
    log_std_end: float | None = None    # ... and at its end, linear in between
    lr_start: float | None = None       # the policy's Adam step at the stage's start; None: TrainConfig.policy_lr
    lr_end: float | None = None         # ... and at its end, linear in between

    def __post_init__(self) -> None:
        check_mode(self.rfc)
        if self.samples <= 0:
            raise ValueError(f"a stage needs a positive sample budget, got {self.samples}")
        for a in (self.assist_start, self.assist_end):
            if not 0.0 <= a <= 1.0:
                raise ValueError(f"assist strengths are in [0, 1], got {a}")
        for a in (self.cap_start, self.cap_end):
            if not 0.0 <= a <= 1.0:
                raise ValueError(f"root caps are in [0, 1], got {a}")
        if (self.cap_start, self.cap_end) != (1.0, 1.0) and self.rfc != "footroot":
            raise ValueError(f"a root cap needs rfc 'footroot', this stage has {self.rfc!r}")
        _check_optional_ramp("log-std", self.log_std_start, self.log_std_end,
                             lambda a: -7.0 <= a <= 1.0, "action log-stds are in [-7, 1]")
        _check_optional_ramp("learning rate", self.lr_start, self.lr_end,
                             lambda a: 0.0 <= a <= 1e-2,
                             "policy learning rates are in [0, 1e-2] (0: only the value function learns)")

    def _at(self, done: int, start: float, end: float) -> float:
        f = min(max(done / self.samples, 0.0), 1.0)
        return start + (end - start) * f

    def assist(self, done: int) -> float:
        """The guide-force strength after ``done`` of the stage's samples."""
        return self._at(done, self.assist_start, self.assist_end)

    def root_cap(self, done: int) -> float:
        """The root wrench's limit (rfc footroot, body weights) after ``done`` of the stage's samples."""
        return self._at(done, self.cap_start, self.cap_end)

    def log_std(self, done: int) -> float | None:
        """The policy's fixed action log-std after ``done`` of the stage's samples (None: the
        stage leaves it as it is): lowering it late trades exploration for precise tracking."""
        return self._optional_at(done, self.log_std_start, self.log_std_end, None)

    def policy_lr(self, done: int, default: float) -> float:
        """The policy's Adam step after ``done`` of the stage's samples (``default``, the
        run's ``policy_lr``, where the stage sets none): a late, smaller step polishes a
        policy whose updates stop at the KL limit after one epoch."""
        return self._optional_at(done, self.lr_start, self.lr_end, default)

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
    ``"footroot:3e6:cap=0.2>0,foot:1e6"``: foot forces with a root wrench whose limit anneals
    from 0.2 body weights to 0, then foot forces only; ``"relay:2e6:logstd=-2.3>-2.9"``: the
    policy's fixed action log-std lowered from -2.3 to -2.9 over the stage; ``lr=1e-4>2e-5``:
    the policy's Adam step lowered over the stage; ``lr=0``: the policy holds still while the
    value function learns (a warm-up for ``--init``, whose value function starts afresh) (a
    field is ``assist=``, ``cap=``, ``logstd=``, ``lr=`` or a bare assist)."""
    out = []
    for part in text.split(","):
        fields = part.strip().split(":")
        if len(fields) < 2:
            raise ValueError(f"a stage is MODE:SAMPLES[:ASSIST[>END]][:cap=|logstd=|lr=A[>B]], got {part!r}")
        ramps = {"assist": (0.0, 0.0), "cap": (1.0, 1.0), "logstd": (None, None), "lr": (None, None)}
        for extra in fields[2:]:
            key, eq, value = extra.partition("=")
            key, value = (key, value) if eq else ("assist", extra)
            if key not in ramps:
                raise ValueError(f"unknown stage field {key!r} in {part!r} (expected assist=, cap=, logstd= or lr=)")
            ramps[key] = _ramp(value, part)
        out.append(Stage(fields[0], int(float(fields[1])), *ramps["assist"], *ramps["cap"],
                         *ramps["logstd"], *ramps["lr"]))
    return out


@dataclass
class TrainConfig:
    out: str = "runs/controller"              # run directory: TensorBoard logs, checkpoint.pt
    motions: list[str] = field(default_factory=list)  # motion paths; empty: ../shared, else built-in
    mirrored: bool = True                     # add left-right mirrored copies of every clip
    stages: str = "all:1e6,foot:9e6"          # curriculum: RFC mode and samples per stage
    n_workers: int = 2                        # sampling processes (or Dask tasks)
    scheduler: str | None = None              # Dask scheduler address; None: local processes
    envs_per_worker: int = 16                 # environments stepped together per worker
    steps_per_env: int = 256                  # steps per environment per iteration
    window: int = 300                         # most frames per episode
    substeps: int = 6                         # physics steps per control step
    velocity_feedforward: bool = True         # servos damp towards the reference's joint velocity
    foot_gate: str = "contact"                # foot forces while touching; "near": UHC's 0.12 m test
    fail_on: str = "mean"                     # episodes end on the mean joint distance, or "max"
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

    def stage_list(self) -> list[Stage]:
        return parse_stages(self.stages)

    def env_config(self, rfc: str) -> EnvConfig:
        return EnvConfig(rfc=rfc, substeps=self.substeps, window=self.window,
                         velocity_feedforward=self.velocity_feedforward, foot_gate=self.foot_gate,
                         fail_on=self.fail_on)


class HardNegatives:
    """Per clip, the last ``history`` outcomes and an EWMA of success ``s`` (starting at 0);
    clips are drawn with probability p * softmax(-s / tau) + (1 - p) * w / sum(w), where the
    base weights ``w`` are 1 unless given (a curriculum that favours some categories)."""

    def __init__(self, n: int, *, tau: float, alpha: float, history: int, p_hard: float,
                 base_weights: np.ndarray | None = None) -> None:
        self.s = np.zeros(n)
        self.hist = [deque(maxlen=history) for _ in range(n)]
        self.tau, self.alpha, self.p_hard = tau, alpha, p_hard
        w = np.ones(n) if base_weights is None else np.asarray(base_weights, dtype=float)
        if w.shape != (n,) or not np.all(w > 0):
            raise ValueError(f"base_weights: expected {n} positive numbers, got shape {w.shape}")
        self.base = w / w.sum()

    def record(self, clip: int, success: bool) -> None:
        self.s[clip] = (1 - self.alpha) * self.s[clip] + self.alpha * float(success)
        self.hist[clip].append(bool(success))

    def probs(self) -> np.ndarray:
        z = -self.s / self.tau
        hard = np.exp(z - z.max())
        hard /= hard.sum()
        return self.p_hard * hard + (1 - self.p_hard) * self.base

    def state_dict(self) -> dict:
        return {"s": self.s.copy(), "hist": [list(h) for h in self.hist]}

    def load_state_dict(self, st: dict) -> None:
        self.s = np.asarray(st["s"], dtype=float)
        for h, v in zip(self.hist, st["hist"]):
            h.clear()
            h.extend(v)


def swap_rfc_head(net: ActorCritic, new_rfc: str, *, old_rfc: str | None = None) -> ActorCritic:
    """A copy of ``net`` whose actor acts for rfc ``new_rfc``: the first ``BASE_ACTION_DIM``
    rows (PD targets and gains) keep their weights, and so does every residual-force block
    the two modes share (``rfc.rfc_blocks``: RFC-Root's wrench in ``footroot``'s last 6 rows,
    ``footroot``'s foot forces as RFC-Foot's); the other rows start small as at
    initialisation. ``old_rfc`` None: no block is shared."""
    new = ActorCritic(net.obs_dim, action_dim(new_rfc), copy.deepcopy(net.config))
    rows = [(slice(0, BASE_ACTION_DIM), slice(0, BASE_ACTION_DIM))]
    if old_rfc is not None:
        if net.act_dim != action_dim(old_rfc):
            raise ValueError(f"the net acts with {net.act_dim} numbers, rfc {old_rfc!r} has {action_dim(old_rfc)}")
        def starts(mode):
            out, at = {}, BASE_ACTION_DIM
            for name, n in rfc_blocks(mode):
                out[name] = slice(at, at + n)
                at += n
            return out
        old, fresh_blocks = starts(old_rfc), starts(new_rfc)
        rows += [(old[k], fresh_blocks[k]) for k in old if k in fresh_blocks]
    last = len(net.actor) - 1
    state = net.state_dict()
    fresh = new.state_dict()
    for k, v in state.items():
        if k in (f"actor.{last}.weight", f"actor.{last}.bias"):
            for src, dst in rows:
                fresh[k][dst] = v[src]
        elif k != "log_std":
            fresh[k] = v
    new.load_state_dict(fresh)
    return new


def _library(config: TrainConfig):
    from controller.library import MotionLibrary, default_motion_paths
    paths = list(config.motions) or default_motion_paths()
    lib, report = MotionLibrary.load(paths, mirrored=config.mirrored, jobs=config.n_workers)
    for _path, message in report.failed:
        print(f"skipping a clip that failed to import: {message}", flush=True)
    return lib, paths


class Trainer:
    """State of one training run (see the module docstring)."""

    def __init__(self, config: TrainConfig, *, resume: bool = False,
                 init: str | Path | None = None) -> None:
        self.config = config
        torch.manual_seed(config.seed)
        self.out = Path(config.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.ckpt_path = self.out / "checkpoint.pt"
        self.stages = config.stage_list()
        lib, paths = _library(config)
        self.library = lib
        self.names = lib.names("train")
        self.spec = LibrarySpec(paths=tuple(paths), mirrored=config.mirrored, names=tuple(self.names))
        self.categories = [lib.clips[n].category for n in self.names]
        if not config.boost > 0:
            raise ValueError(f"boost must be > 0 (a weight on the boosted categories), got {config.boost}")
        unknown = set(config.boost_categories) - set(self.categories)
        if unknown:
            raise ValueError(f"boost_categories: {sorted(unknown)} are not categories of the training "
                             f"split (it has {sorted(set(self.categories))})")
        base = [config.boost if cat in config.boost_categories else 1.0 for cat in self.categories]
        self.hard = HardNegatives(len(self.names), tau=config.tau, alpha=config.ewma_alpha,
                                  history=config.history, p_hard=config.hard_negative_prob,
                                  base_weights=np.array(base))
        self.stage = 0
        self.stage_samples = 0
        self.samples = 0
        self.iteration = 0
        self.wall = 0.0
        self.samples_per_stage: list[int] = [0] * len(self.stages)
        self.design_pools: list[list] = []      # each worker's recent designs (DesignPool)
        self.lineage: list[dict] = []           # the runs a warm start continues (checkpoint.lineage_of)
        self.norm = ObsNormalizer(OBS_DIM)
        self.net = ActorCritic(OBS_DIM, action_dim(self.stages[0].rfc),
                               NetConfig(hidden=list(config.hidden), log_std=config.log_std))
        self._make_optimizers()
        if resume and self.ckpt_path.exists():
            self._load(torch.load(self.ckpt_path, weights_only=False))
        elif init is not None:
            self._warm_start(init)
        from torch.utils.tensorboard import SummaryWriter
        self.writer = SummaryWriter(str(self.out / "tb"))

    def _make_optimizers(self) -> None:
        self.opt_pi = torch.optim.Adam(self.net.actor.parameters(), lr=self.config.policy_lr)
        self.opt_v = torch.optim.Adam(self.net.critic.parameters(), lr=self.config.value_lr)

    # ---- checkpoints --------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"net": self.net.state_dict(), "describe": self.net.describe(),
                "opt_pi": self.opt_pi.state_dict(), "opt_v": self.opt_v.state_dict(),
                "obs_norm": self.norm.state_dict(), "hard": self.hard.state_dict(),
                "stage": self.stage, "stage_samples": self.stage_samples, "samples": self.samples,
                "samples_per_stage": list(self.samples_per_stage), "iteration": self.iteration,
                "wall_seconds": self.wall, "config": asdict(self.config), "names": self.names,
                "split": dict(self.library.split), "torch_rng": torch.get_rng_state(),
                "design_pools": [[d.array() for d in pool] for pool in self.design_pools],
                "lineage": list(self.lineage)}

    def _load(self, st: dict) -> None:
        if st["names"] != self.names:
            raise ValueError(f"{self.ckpt_path} was trained on another clip list "
                             f"({len(st['names'])} clips, this library gives {len(self.names)}); "
                             "resume with the same motions")
        self.net = ActorCritic.from_description(st["describe"])
        self.net.load_state_dict(st["net"])
        self._make_optimizers()
        self.opt_pi.load_state_dict(st["opt_pi"])
        self.opt_v.load_state_dict(st["opt_v"])
        self.norm.load_state_dict(st["obs_norm"])
        self.hard.load_state_dict(st["hard"])
        self.stage, self.stage_samples, self.samples = st["stage"], st["stage_samples"], st["samples"]
        done = list(st["samples_per_stage"])      # --stages may add stages after the saved ones
        self.samples_per_stage = done + [0] * (len(self.stages) - len(done))
        self.iteration, self.wall = st["iteration"], st["wall_seconds"]
        self.design_pools = [[Design.from_array(d) for d in pool] for pool in st.get("design_pools", [])]
        self.lineage = list(st.get("lineage", []))
        torch.set_rng_state(st["torch_rng"])
        progress = self.out / "progress.jsonl"
        if progress.exists():   # drop the lines of iterations after the checkpoint
            keep = []
            for line in progress.read_text().splitlines():
                try:
                    if json.loads(line)["iter"] <= self.iteration:
                        keep.append(line)
                except (json.JSONDecodeError, KeyError, TypeError):
                    pass        # a line a kill cut short (or an empty one)
            tmp = progress.with_name(progress.name + ".tmp")
            tmp.write_text("".join(line + "\n" for line in keep))
            tmp.replace(progress)
        print(f"resumed {self.ckpt_path}: iteration {self.iteration}, {self.samples} samples, "
              f"stage {self.stage} ({self.stages[min(self.stage, len(self.stages) - 1)].rfc})", flush=True)

    def _warm_start(self, path: str | Path) -> None:
        """Start from a shipped controller's actor and observation statistics (the value
        function and optimiser start afresh): a new run that continues an earlier one."""
        from controller.checkpoint import Controller, lineage_of
        ctrl = Controller.load(path)
        self.lineage = lineage_of(ctrl, str(path))
        if ctrl.net.obs_dim != OBS_DIM:
            raise ValueError(f"{path}: observations of {ctrl.net.obs_dim} numbers, this code has {OBS_DIM}")
        rfc = self.stages[self.stage].rfc
        net = ctrl.net if ctrl.rfc == rfc else swap_rfc_head(ctrl.net, rfc, old_rfc=ctrl.rfc)
        state = self.net.state_dict()
        state.update({k: v for k, v in net.state_dict().items() if k.startswith("actor.")})
        self.net.load_state_dict(state)
        self.norm = ctrl.norm
        print(f"warm start from {path} ({ctrl.info.get('samples', 0)} samples)", flush=True)

    def save(self) -> None:
        tmp = self.ckpt_path.with_suffix(".tmp")
        torch.save(self.state_dict(), tmp)
        tmp.replace(self.ckpt_path)

    # ---- one iteration --------------------------------------------------------------------
    def _tasks(self, rfc: str, assist: float = 0.0, root_cap: float = 1.0) -> list[CollectTask]:
        c = self.config
        weights = {k: v.detach().numpy().copy() for k, v in self.net.state_dict().items()}
        probs = self.hard.probs()
        return [CollectTask(library=self.spec, env=c.env_config(rfc), policy=self.net.describe(),
                            weights=weights, obs_norm=self.norm.state_dict(), clip_probs=probs,
                            designs=DesignDistribution(*c.design_mix), n_envs=c.envs_per_worker,
                            n_steps=c.steps_per_env, gamma=c.gamma, lam=c.lam,
                            seed=c.seed * 1_000_003 + self.iteration * 101 + w,
                            new_design_prob=c.new_design_prob, assist=assist, root_cap=root_cap,
                            recent_designs=list(self.design_pools[w]) if w < len(self.design_pools) else [])
                for w in range(c.n_workers)]

    def update(self, batch: Batch) -> dict[str, float]:
        """PPO epochs on ``batch``; returns the numbers to log."""
        c = self.config
        torch.set_num_threads(c.torch_threads)
        obs = torch.as_tensor(self.norm.normalize(batch.obs), dtype=torch.float32)
        act = torch.as_tensor(batch.actions)
        adv = torch.as_tensor(batch.advantages, dtype=torch.float32)
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        ret = torch.as_tensor(batch.returns, dtype=torch.float32)
        with torch.no_grad():
            logp_old = torch.cat([self.net.dist(obs[i:i + 8192]).log_prob(act[i:i + 8192]).sum(-1)
                                  for i in range(0, len(obs), 8192)])
        n = len(obs)
        stats = defaultdict(list)
        gen = torch.Generator().manual_seed(c.seed * 7919 + self.iteration)
        stop = False
        for epoch in range(c.epochs):
            perm = torch.randperm(n, generator=gen)
            for start in range(0, n, c.minibatch):
                idx = perm[start:start + c.minibatch]
                dist = self.net.dist(obs[idx])
                logp = dist.log_prob(act[idx]).sum(-1)
                log_ratio = logp - logp_old[idx]
                ratio = log_ratio.exp()
                a = adv[idx]
                pg_loss = -torch.min(ratio * a, ratio.clamp(1 - c.clip, 1 + c.clip) * a).mean()
                v_loss = 0.5 * ((self.net.value(obs[idx]) - ret[idx]) ** 2).mean()
                self.opt_pi.zero_grad()
                self.opt_v.zero_grad()
                (pg_loss + v_loss).backward()
                torch.nn.utils.clip_grad_norm_(self.net.actor.parameters(), c.max_grad_norm)
                torch.nn.utils.clip_grad_norm_(self.net.critic.parameters(), c.max_grad_norm)
                self.opt_pi.step()
                self.opt_v.step()
                with torch.no_grad():
                    kl = ((ratio - 1) - log_ratio).mean().item()
                stats["kl"].append(kl)
                stats["clipfrac"].append(((ratio - 1).abs() > c.clip).float().mean().item())
                stats["pg_loss"].append(pg_loss.item())
                stats["v_loss"].append(v_loss.item())
            if np.mean(stats["kl"][-max(1, n // c.minibatch):]) > c.target_kl:
                stop = True
                break
        out = {k: float(np.mean(v)) for k, v in stats.items()}
        out["epochs"] = epoch + 1
        out["kl_stop"] = float(stop)
        return out

    def _switch_stage(self) -> None:
        rfc = self.stages[self.stage].rfc
        if action_dim(rfc) != self.net.act_dim:
            old = [s.rfc for s in self.stages[:self.stage] if action_dim(s.rfc) == self.net.act_dim]
            with torch.random.fork_rng():       # the new head's init must not depend on history
                torch.manual_seed(self.config.seed * 1000 + self.stage)
                self.net = swap_rfc_head(self.net, rfc, old_rfc=old[-1] if old else None)
            self._make_optimizers()
        print(f"stage {self.stage}: rfc {self.stages[self.stage].rfc}", flush=True)

    def run(self, *, max_iterations: int | None = None, max_minutes: float | None = None) -> None:
        """Train until every stage's budget is spent (or the given limits); checkpoints every
        ``checkpoint_minutes`` and at the end."""
        c = self.config
        last_ckpt = time.time()
        started = time.time()
        done_iters = 0
        while self.stage < len(self.stages):
            stage = self.stages[self.stage]
            if self.stage_samples >= stage.samples:
                self.stage += 1
                self.stage_samples = 0
                if self.stage < len(self.stages):
                    self._switch_stage()
                continue
            if self.net.act_dim != action_dim(stage.rfc):
                self._switch_stage()
            t0 = time.time()
            assist, cap = stage.assist(self.stage_samples), stage.root_cap(self.stage_samples)
            log_std = stage.log_std(self.stage_samples)
            if log_std is not None:
                self.net.log_std.fill_(log_std)
            lr = stage.policy_lr(self.stage_samples, c.policy_lr)
            for group in self.opt_pi.param_groups:   # a loaded optimiser state carries its own
                group["lr"] = lr
            batches = collect_parallel(self._tasks(stage.rfc, assist, cap), n_jobs=c.n_workers,
                                       scheduler=c.scheduler)
            self.design_pools = [list(b.recent_designs) for b in batches]
            batch = Batch.concat(batches)
            t_collect = time.time() - t0
            stats = self.update(batch)
            self.norm.update(batch.obs)
            for ep in batch.episodes:
                self.hard.record(ep["clip_id"], ep["success"])
            n = len(batch.obs)
            self.samples += n
            self.stage_samples += n
            self.samples_per_stage[self.stage] += n
            self.iteration += 1
            dt = time.time() - t0
            self.wall += dt
            stats["collect_s"], stats["update_s"] = t_collect, dt - t_collect
            stats["assist"] = assist
            stats["log_std"] = float(self.net.log_std.mean())
            stats["policy_lr"] = lr
            if stage.rfc == "footroot":
                stats["root_cap"] = cap
            self._log(batch, stats, n / dt, n / max(t_collect, 1e-9), stage.rfc)
            done_iters += 1
            if time.time() - last_ckpt > 60 * c.checkpoint_minutes:
                self.save()
                last_ckpt = time.time()
            if max_iterations is not None and done_iters >= max_iterations:
                break
            if max_minutes is not None and time.time() - started > 60 * max_minutes:
                break
        self.save()

    def _log(self, batch: Batch, stats: dict, sps: float, collect_sps: float, rfc: str) -> None:
        w, i = self.writer, self.samples
        eps = batch.episodes
        success = float(np.mean([e["success"] for e in eps])) if eps else float("nan")
        w.add_scalar("perf/samples_per_s", sps, i)
        w.add_scalar("perf/collect_samples_per_s", collect_sps, i)
        w.add_scalar("train/reward_per_step", float(batch.rewards.mean()), i)
        for k, v in batch.terms.items():
            w.add_scalar(f"reward_terms/{k}", float(v.mean()), i)
        for k, v in stats.items():
            w.add_scalar(f"ppo/{k}", v, i)
        if eps:
            w.add_scalar("episodes/return", float(np.mean([e["return"] for e in eps])), i)
            w.add_scalar("episodes/length", float(np.mean([e["length"] for e in eps])), i)
            w.add_scalar("episodes/success", success, i)
        by_cat = defaultdict(list)
        for ci, cat in enumerate(self.categories):
            if self.hard.hist[ci]:
                by_cat[cat].extend(self.hard.hist[ci])
        for cat, v in by_cat.items():
            w.add_scalar(f"success_by_category/{cat}", float(np.mean(v)), i)
        w.add_scalar("train/hard_negative_mean_s", float(self.hard.s.mean()), i)
        line = {"iter": self.iteration, "samples": self.samples, "rfc": rfc, "sps": round(sps),
                "reward": round(float(batch.rewards.mean()), 4), "episodes": len(eps),
                "ep_len": round(float(np.mean([e["length"] for e in eps])), 1) if eps else None,
                "success": round(success, 3), "kl": round(stats["kl"], 4),
                "clipfrac": round(stats["clipfrac"], 3), "v_loss": round(stats["v_loss"], 4),
                "s_mean": round(float(self.hard.s.mean()), 3), "collect_s": round(stats["collect_s"], 1),
                "update_s": round(stats["update_s"], 1), "assist": round(stats["assist"], 3),
                "log_std": round(stats["log_std"], 3), "policy_lr": stats["policy_lr"],
                "hours": round(self.wall / 3600, 3)}
        if "root_cap" in stats:
            line["root_cap"] = round(stats["root_cap"], 3)
            cap = stats["root_cap"]
            line["root_bw"] = round(float(np.abs(np.clip(batch.actions[:, -6:], -cap, cap)).mean()), 4)
        print(json.dumps(line), flush=True)
        with open(self.out / "progress.jsonl", "a") as fh:
            fh.write(json.dumps(line) + "\n")
