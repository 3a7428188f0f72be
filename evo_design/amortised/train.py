"""Training the amortised design model with the frozen controller as the judge: the paper's PPO
design objective, across the clips of a library instead of one search's targets.

Each update draws ``clips_per_update`` training clips (a clip the base body fails drawn
``hard_boost`` times as often), samples ``designs_per_clip`` points from the model for each
(conditioned on that clip's features, ``encoding.clip_features``), scores every design on its
clip with the evaluator (the search's objective, ``objective``; the clip cut to its first
``window`` frames, as the controller trained on windows), and takes PPO's clipped-surrogate
steps on the mixture's likelihood of the points. The advantage of a point is its return
against the other points of its clip (minus their mean, over their spread), so clips whose
returns differ in scale weigh alike and no value function is needed: the design is a one-step
episode whose reward is the whole return (as in ``evo_design.search.ppo``). ``target_kl``
bounds each update by a sample estimate of KL(old || new) on the batch's points (mean of
r - 1 - log r, r the likelihood ratio: unbiased and never negative).

Everything is seeded by (``seed``, update): the same run gives the same model. The state
(model, optimiser, updates done, the log) is saved after every update and the evaluator's
results go to a result store, so a killed run resumes where it stopped and simulates no pair
twice; ``progress.jsonl`` gets one line per update.
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch

from bodies import Design
from controller.files import read_plain, save_plain
from controller.motion.clip import Clip
from evo_design.amortised.encoding import FEATURES, clip_features
from evo_design.amortised.model import DesignModel, ModelSpec
from evo_design.errors import SettingError
from evo_design.evaluator import Evaluator, design_key, failed_result
from evo_design.search.common import (DEFAULT_PRESET, DEFAULT_SYMMETRIC, INFEASIBLE, SearchSpace,
                                      check_constraints, resolve_all)

__all__ = ["DesignModelConfig", "ModelTrainer", "window_clip"]

STATE_FORMAT = "evo-design design model training 1"


@dataclass
class DesignModelConfig:
    updates: int = 200                 # PPO updates
    clips_per_update: int = 8          # training clips drawn per update
    designs_per_clip: int = 8          # points sampled per drawn clip
    hard_boost: float = 4.0            # draw weight of a clip the base body fails (others: 1)
    window: int = 300                  # most frames of a clip played per design
    objective: str = "episode"         # the search objective a design is scored by
    epochs: int = 10                   # Adam steps per update (full batch)
    lr: float = 1e-4                   # Adam step (1e-3: KL 0.4-92, median 0.9, in one step)
    clip: float = 0.2                  # PPO ratio clip
    target_kl: float = 0.05            # stop an update's steps past this KL estimate
    components: int = 4                # mixture components
    hidden: list[int] = field(default_factory=lambda: [128, 128])   # MLP widths
    sigma0: float = 0.3                # initial spread (normalised units)
    preset: str = DEFAULT_PRESET       # the search space's preset (evo_design.presets)
    symmetric: bool = DEFAULT_SYMMETRIC  # the symmetric half of the design vector
    seed: int = 0

    def space(self) -> SearchSpace:
        """The search space the model proposes in: the preset's, its constraints applied."""
        from evo_design.presets import preset_named
        constraints = check_constraints(preset_named(self.preset).merged(()))
        return SearchSpace(symmetric=self.symmetric, preset=self.preset, constraints=constraints)

    def check(self) -> None:
        for name in ("updates", "clips_per_update", "designs_per_clip", "window", "epochs",
                     "components"):
            if getattr(self, name) < 1:
                raise SettingError(f"design model: {name} must be >= 1, got {getattr(self, name)}")
        if self.designs_per_clip < 2:
            raise SettingError("design model: designs_per_clip must be >= 2 (advantages are "
                               "relative to a clip's other designs)")
        if self.hard_boost <= 0 or not 0 < self.clip < 1 or self.lr <= 0 or self.sigma0 <= 0:
            raise SettingError(f"design model: hard_boost, lr and sigma0 must be > 0 and clip in "
                               f"(0, 1): {self.hard_boost}, {self.lr}, {self.sigma0}, {self.clip}")


def window_clip(clip: Clip, frames: int) -> Clip:
    """``clip``'s first ``frames`` frames (the clip itself when it is no longer), renamed
    ``NAME[:frames]`` so its results are not taken for the whole clip's."""
    if clip.n_frames <= frames:
        return clip
    from dataclasses import replace
    return replace(clip, name=f"{clip.name}[:{frames}]", root_pos=clip.root_pos[:frames],
                   rot=clip.rot[:frames])


def _advantages(returns: np.ndarray) -> np.ndarray:
    """Each return against its group's: (R - mean) / (std + 1e-8 x scale); a group of equal
    returns gives zeros."""
    r = np.asarray(returns, dtype=np.float64)
    spread = r.std()
    scale = max(abs(r.mean()), 1.0)
    return (r - r.mean()) / (spread + 1e-8 * scale) if spread > 1e-9 * scale else np.zeros_like(r)


class ModelTrainer:
    """The training of one design model in ``out`` (``state.pt``, ``model.pt``,
    ``progress.jsonl``, ``evaluations.jsonl`` through the evaluator's store)."""

    def __init__(self, clips: Sequence[Clip], *, evaluator: Evaluator, config: DesignModelConfig,
                 out: str | Path, resume: bool = False, info: dict | None = None,
                 log: Callable[[str], None] = print) -> None:
        config.check()
        if not clips:
            raise SettingError("design model: no training clips")
        names = [c.name for c in clips]
        if len(set(names)) != len(names):
            raise SettingError("design model: training clip names must be unique")
        self.config, self.evaluator, self.log = config, evaluator, log
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.clips = list(clips)
        self.played = [window_clip(c, config.window) for c in self.clips]
        self.features = np.stack([clip_features(c) for c in self.clips])
        self.space = config.space()
        self.info = dict(info or {})
        state_path = self.out / "state.pt"
        if resume and state_path.exists():
            self._load(state_path)
        else:
            if state_path.exists():
                raise SettingError(f"{state_path}: a training is saved here; resume it or "
                                   "choose another folder")
            mean, std = self.features.mean(axis=0), self.features.std(axis=0)
            spec = ModelSpec(n_features=len(FEATURES), dimension=self.space.dimension,
                             components=config.components, hidden=list(config.hidden),
                             sigma0=config.sigma0, x0=[float(v) for v in self.space.x0()],
                             feature_mean=mean.tolist(), feature_std=std.tolist(),
                             space=asdict(self.space), seed=config.seed)
            torch.manual_seed(config.seed)
            self.model = DesignModel(spec)
            self.opt = torch.optim.Adam(self.model.parameters(), lr=config.lr)
            self.update = 0
            self.pairs = 0
            self.steps = 0                # control steps simulated (the base body's too)
            self.seconds = 0.0
            self.base: dict[str, float] = {}
        self._started = time.perf_counter()
        self._base_results()

    # ---- the base body on every training clip (the draw weights, the log's yardstick) ----
    def _base_results(self) -> None:
        todo = [c for c in self.played if c.name not in self.base]
        if not todo:
            return
        rows = self.evaluator.evaluate([Design.default()], todo)[0]
        self.steps += sum(r.steps for r in rows)
        for r in rows:
            self.base[r.clip] = (float(r.objective(self.config.objective)), bool(r.success))

    def _draw_weights(self) -> np.ndarray:
        w = np.array([self.config.hard_boost if not self.base[c.name][1] else 1.0
                      for c in self.played])
        return w / w.sum()

    # ---- one update --------------------------------------------------------------------
    def step(self) -> dict:
        """One update: draw, sample, score, PPO steps; returns its log line."""
        c = self.config
        t0 = time.perf_counter()
        rng = np.random.default_rng([c.seed, self.update])
        k = min(c.clips_per_update, len(self.played))
        chosen = rng.choice(len(self.played), size=k, replace=False, p=self._draw_weights())
        feats, points, advs, rows_all = [], [], [], []
        for j, i in enumerate(chosen.tolist()):
            xs, _ = self.model.sample(self.features[i], c.designs_per_clip,
                                      seed=c.seed * 1_000_003 + self.update * 101 + j)
            resolved = resolve_all(self.space, list(xs), self.evaluator)
            feasible = [d for d, why in resolved if not why]
            scored = iter(self.evaluator.evaluate(feasible, [self.played[i]]) if feasible else [])
            rows = [next(scored)[0] if not why else failed_result(design_key(d), self.played[i], why)
                    for d, why in resolved]                 # no projection fits: scored 0, not run
            returns = np.array([r.objective(c.objective) if not r.error.startswith(INFEASIBLE)
                                else 0.0 for r in rows])
            feats.append(np.repeat(self.features[i][None], len(xs), axis=0))
            points.append(xs)
            advs.append(_advantages(returns))
            rows_all.append((self.played[i].name, rows, returns))
        self.pairs += sum(len(r[1]) for r in rows_all)
        self.steps += sum(r.steps for _, rows, _ in rows_all for r in rows
                          if not r.error.startswith(INFEASIBLE))
        f = torch.as_tensor(np.concatenate(feats), dtype=torch.float32)
        x = torch.as_tensor(np.concatenate(points), dtype=torch.float32)
        a = torch.as_tensor(np.concatenate(advs), dtype=torch.float32)
        with torch.no_grad():
            old = self.model.log_prob(f, x)
        kl, steps = 0.0, 0
        for _ in range(c.epochs):
            new = self.model.log_prob(f, x)
            log_ratio = (new - old).detach()          # KL(old || new), the k3 estimate: >= 0
            kl = float((torch.exp(log_ratio) - 1 - log_ratio).mean())
            if steps and kl > c.target_kl:
                break
            ratio = torch.exp(new - old)
            loss = -torch.min(ratio * a, torch.clamp(ratio, 1 - c.clip, 1 + c.clip) * a).mean()
            self.opt.zero_grad()
            loss.backward()
            self.opt.step()
            steps += 1
        self.update += 1
        dt = time.perf_counter() - t0
        line = self._line(rows_all, kl=kl, steps=steps, seconds=dt)
        self._save(line)
        return line

    def _line(self, rows_all, *, kl: float, steps: int, seconds: float) -> dict:
        success, beat, gain = [], [], []
        for name, rows, returns in rows_all:
            base_ret, _ = self.base[name]
            success += [r.success for r in rows]
            beat += [ret > base_ret for ret in returns]
            frames = max(rows[0].steps, 1)
            gain += [(ret - base_ret) / frames for ret in returns]
        weights, _, stds = self.model.mixture(self.features[0])
        return {"update": self.update, "pairs": self.pairs, "steps": self.steps, "success": round(float(np.mean(success)), 4),
                "beat_base": round(float(np.mean(beat)), 4),
                "gain_per_step": round(float(np.mean(gain)), 5), "kl": round(kl, 5),
                "adam_steps": steps, "mixture_max": round(float(weights.max()), 3),
                "std_mean": round(float(stds.mean()), 4), "seconds": round(seconds, 2),
                "hours": round((self.seconds + time.perf_counter() - self._started) / 3600, 4)}

    # ---- the loop and the files -----------------------------------------------------------
    def run(self, *, max_updates: int | None = None) -> None:
        """Updates until ``config.updates`` (or ``max_updates`` more), saving after each."""
        done = 0
        while self.update < self.config.updates and (max_updates is None or done < max_updates):
            line = self.step()
            self.log(json.dumps(line))
            done += 1

    def model_info(self) -> dict:
        """What the model file records: the run's ``info``, the controller it was trained
        against (``checkpoint_sha256``, ``judge``: the evaluator's, ``evo_design.judge``; what
        ``design-for`` checks), the settings, the clips and the cost."""
        judge = getattr(self.evaluator, "judge", None)
        own = ({"checkpoint_sha256": judge.controller_sha256, "judge": judge.record()}
               if judge is not None else {})
        return {**own, **self.info, "config": asdict(self.config), "trained_on": [c.name for c in self.clips],
                "updates": self.update, "pairs": self.pairs, "steps": self.steps,
                "hours": (self.seconds + time.perf_counter() - self._started) / 3600,
                "features": list(FEATURES)}

    def _save(self, line: dict) -> None:
        with open(self.out / "progress.jsonl", "a") as fh:
            fh.write(json.dumps(line) + "\n")
        seconds = self.seconds + time.perf_counter() - self._started
        state = {"format": STATE_FORMAT, "config": asdict(self.config),
                 "clips": [c.name for c in self.clips], "spec": asdict(self.model.spec),
                 "model": self.model.state_dict(), "opt": self.opt.state_dict(),
                 "update": self.update, "pairs": self.pairs, "steps": self.steps,
                 "seconds": seconds,
                 "base": self.base}
        save_plain(state, self.out / "state.pt")        # tensors and plain data
        self.model.save(self.out / "model.pt", info=self.model_info())

    def _load(self, path: Path) -> None:
        st = read_plain(path, what="design-model training state", error=SettingError)
        where = f"{path}"
        if not isinstance(st, dict) or st.get("format") != STATE_FORMAT:
            raise SettingError(f"{where}: not a design-model training state")
        if st["config"] != asdict(self.config):
            diff = sorted(k for k in st["config"] if st["config"][k] != asdict(self.config).get(k))
            raise SettingError(f"{where}: saved with other settings ({', '.join(diff)}); "
                               "resume with the same ones")
        if st["clips"] != [c.name for c in self.clips]:
            raise SettingError(f"{where}: saved for other training clips")
        self.model = DesignModel(ModelSpec(**st["spec"]))
        self.model.load_state_dict(st["model"])
        self.opt = torch.optim.Adam(self.model.parameters(), lr=self.config.lr)
        self.opt.load_state_dict(st["opt"])
        self.update, self.pairs, self.seconds = st["update"], st["pairs"], st["seconds"]
        self.steps = st["steps"]
        self.base = {k: tuple(v) for k, v in st["base"].items()}

