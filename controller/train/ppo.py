"""PPO for the universal, body-conditioned imitation controller, readable top to bottom.

Each iteration: workers (``controller.train.experience``) roll the current policy out on clips drawn by
hard-negative mining, on bodies drawn from the training design distribution; then clipped-
surrogate PPO epochs update the policy and value function; the observation statistics are
updated last (workers and update saw the same ones). Stages run in order, each with its own RFC
mode and sample budget (a curriculum, e.g. RFC-All then RFC-Foot: the policy's residual-force
head is replaced between stages, everything else carries over). The run directory holds
TensorBoard logs and ``checkpoint.pt``; ``resume=True`` continues exactly where it stopped.
"""
from __future__ import annotations

import json
import time
from collections import defaultdict, deque
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from bodies.design import Design
from controller.train.design_distribution import DesignDistribution
from controller.sim.env import action_dim
from controller.sim.features import OBS_DIM
from controller.policy import ActorCritic, NetConfig, ObsNormalizer, swap_rfc_head
from controller.train.config import TrainConfig
from controller.checkpoint import lineage_of, read_checkpoint
from controller.files import save_plain
from controller.train.export import controller_record, load_training_state
from controller.train.experience import (Batch, CollectTask, LibrarySpec, close_clients,
                                         collect_parallel)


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


def _library(config: TrainConfig):
    from controller.motion.library import MotionLibrary, default_motion_paths
    paths = list(config.motions) or default_motion_paths()
    from controller.motion.importing import ImportOptions
    lib, report = MotionLibrary.load(paths, mirrored=config.mirrored, jobs=config.n_workers,
                                     include_scene=config.include_scene,
                                     options=ImportOptions(clean_contacts=config.clean_contacts))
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
        self.spec = LibrarySpec(paths=tuple(paths), mirrored=config.mirrored, names=tuple(self.names),
                                clean_contacts=config.clean_contacts)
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
            self._load(read_checkpoint(self.ckpt_path))     # tensors and plain data only
        elif init is not None:
            self._warm_start(init)
        from torch.utils.tensorboard import SummaryWriter
        self.writer = SummaryWriter(str(self.out / "tb"))

    def close(self) -> None:
        """Release what the run holds open: the Dask client of ``config.scheduler`` (if
        ``run`` connected one) and the TensorBoard writer. Safe to call twice; ``with
        Trainer(...) as t:`` calls it on leaving."""
        if self.config.scheduler:
            close_clients(self.config.scheduler)
        self.writer.close()

    def __enter__(self) -> "Trainer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _make_optimizers(self) -> None:
        self.opt_pi = torch.optim.Adam(self.net.actor.parameters(), lr=self.config.policy_lr)
        self.opt_v = torch.optim.Adam(self.net.critic.parameters(), lr=self.config.value_lr)

    # ---- checkpoints --------------------------------------------------------------------
    def state_dict(self) -> dict:
        st = {"net": self.net.state_dict(), "describe": self.net.describe(),
                "opt_pi": self.opt_pi.state_dict(), "opt_v": self.opt_v.state_dict(),
                "obs_norm": self.norm.state_dict(), "hard": self.hard.state_dict(),
                "stage": self.stage, "stage_samples": self.stage_samples, "samples": self.samples,
                "samples_per_stage": list(self.samples_per_stage), "iteration": self.iteration,
                "wall_seconds": self.wall, "config": asdict(self.config), "names": self.names,
                "split": dict(self.library.split), "torch_rng": torch.get_rng_state(),
                "design_pools": [[d.array() for d in pool] for pool in self.design_pools],
                "lineage": list(self.lineage)}
        st["controller"] = controller_record(st)   # what Controller.load reads back
        return st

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
        ctrl = load_training_state(path)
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
        """``state_dict()`` to ``checkpoint.pt`` as tensors and plain data (numpy arrays as
        tensors of their dtype), through a temporary file."""
        save_plain(self.state_dict(), self.ckpt_path)

    # ---- one iteration --------------------------------------------------------------------
    def _tasks(self, rfc: str, assist: float = 0.0, k_rfc: float | None = None) -> list[CollectTask]:
        c = self.config
        weights = {k: v.detach().numpy().copy() for k, v in self.net.state_dict().items()}
        probs = self.hard.probs()
        return [CollectTask(library=self.spec, env=c.env_config(rfc, k_rfc=k_rfc), policy=self.net.describe(),
                            weights=weights, obs_norm=self.norm.state_dict(), clip_probs=probs,
                            designs=DesignDistribution(*c.design_mix), n_envs=c.envs_per_worker,
                            n_steps=c.steps_per_env, gamma=c.gamma, lam=c.lam,
                            seed=c.seed * 1_000_003 + self.iteration * 101 + w,
                            new_design_prob=c.new_design_prob, assist=assist,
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
            assist = stage.assist(self.stage_samples)
            log_std = stage.log_std(self.stage_samples)
            if log_std is not None:
                self.net.log_std.fill_(log_std)
            lr = stage.policy_lr(self.stage_samples, c.policy_lr)
            for group in self.opt_pi.param_groups:   # a loaded optimiser state carries its own
                group["lr"] = lr
            k_rfc = stage.k_rfc(self.stage_samples, c.k_rfc)
            batches = collect_parallel(self._tasks(stage.rfc, assist, k_rfc), n_jobs=c.n_workers,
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
            stats["k_rfc"] = k_rfc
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
                "k_rfc": stats["k_rfc"],
                "r_rfc": round(float(batch.terms["rfc"].mean()), 4) if "rfc" in batch.terms else None,
                "hours": round(self.wall / 3600, 3)}
        print(json.dumps(line), flush=True)
        with open(self.out / "progress.jsonl", "a") as fh:
            fh.write(json.dumps(line) + "\n")
