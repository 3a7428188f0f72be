"""The shipped controller: the policy's weights (actor only), its observation statistics, and
what it needs to run (environment config, the motion library and split it was trained on,
samples and hours per stage). ``Controller.load`` reads one (or a training checkpoint, which
records the same beside its optimiser state) and acts with the policy's mean action;
``controller.train.export.export_controller`` writes one from a training checkpoint. Both are
files of tensors and plain data, read without running code (``controller.files``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from bodies.errors import InputError
from controller.files import read_plain, save_plain
from controller.sim.env import EnvConfig
from controller.policy import ActorCritic, ObsNormalizer
from controller.sim.rewards import RewardWeights

SHIPPED = Path(__file__).resolve().parents[1] / "data" / "controller" / "controller.pt"
"""The checkpoint the project ships (see ``docs/results.md`` for how it was trained)."""


def reference_options(info: dict, references: str | None = None):
    """The import options (``controller.motion.importing.ImportOptions``) of the references a
    controller was trained on, read off its checkpoint's ``info`` (``clean_contacts``; a
    checkpoint that records none trained on the references as imported), unless
    ``references`` names them (``"imported"`` or ``"cleaned"``). A controller is judged, and a
    body searched for, on references prepared as the controller learned them."""
    from controller.motion.importing import ImportOptions
    cleaned = (references == "cleaned") if references else bool(info.get("clean_contacts", False))
    return ImportOptions(clean_contacts=cleaned)


ACT_BLOCK = 8
"""Rows per product in ``actor_blocks``. One 8-row product costs about as much as two one-row
products, and 16 rows in two of them less than half of 16 one-row products
(``scripts/bench_act.py``); the evaluator's tasks play 2-16 pairs in lockstep."""


def actor_blocks(actor: torch.nn.Sequential, z: torch.Tensor, *, block: int = ACT_BLOCK) -> torch.Tensor:
    """``actor(z)`` for (N, obs_dim) rows, computed as products of exactly ``block`` rows
    (the last block padded with zeros). torch's CPU kernels round a row of a product by the
    product's shape (relative differences of order 1e-7), which would make a rollout's numbers
    depend on the batch it was played in; at one fixed shape a row's result depends neither on
    its place in the block nor on the other rows (tested: ``tests/controller/test_rollouts.py``).
    """
    if block < 1:
        raise ValueError(f"block must be >= 1, got {block}")
    n = len(z)
    pad = (-n) % block
    if pad:
        z = torch.cat([z, z.new_zeros(pad, z.shape[1])])
    return torch.cat([actor(z[i:i + block]) for i in range(0, len(z), block)])[:n]


class CheckpointError(InputError):
    """A file that is not a controller checkpoint, or one this code cannot run."""


REMOVED_FIELDS = {"foot_gate": "contact", "fail_on": "mean"}
"""Settings that were removed (environment and training configs), by the value every run had
unless it asked otherwise: the foot-force gate ``near`` and ``fail_on="max"``."""
REMOVED_VALUES = {"rfc": ("contact", "footroot"), "reward": ("imitation_no_rfc",)}
"""Values of the remaining settings that were removed: the rfc modes ``contact`` and
``footroot``, the reward without its residual-force term."""


def removed_error(source: str, where: str, value: object) -> CheckpointError:
    """The error for a checkpoint (or config) that asks for a removed setting."""
    return CheckpointError(f"{source}: {where} = {value!r}: this setting was removed; "
                           "this code cannot run it")


def drop_removed(values: dict, *, source: str, where: str) -> dict:
    """``values`` (an ``EnvConfig`` or ``TrainConfig`` as a dict) without the removed fields,
    which must hold their old defaults; a ``CheckpointError`` naming ``source``, the field
    (``where.field``) and its value for a removed field or value that is set otherwise."""
    out = dict(values)
    for name, default in REMOVED_FIELDS.items():
        if name in out and out.pop(name) != default:
            raise removed_error(source, f"{where}.{name}", values[name])
    for name, removed in REMOVED_VALUES.items():
        if out.get(name) in removed:
            raise removed_error(source, f"{where}.{name}", out[name])
    return out


@dataclass
class Controller:
    net: ActorCritic
    norm: ObsNormalizer
    env: EnvConfig
    info: dict                          # motions, split, samples per stage, hours, config

    @property
    def rfc(self) -> str:
        return self.env.rfc

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Mean actions for (N, obs_dim) or (obs_dim,) observations, in fixed-shape products
        (``actor_blocks``), so an observation's action does not depend on what it was batched
        with and a rollout's numbers do not depend on its batch."""
        x = np.asarray(obs, dtype=np.float64)
        z = torch.as_tensor(self.norm.normalize(np.atleast_2d(x)), dtype=torch.float32)
        with torch.no_grad():
            out = actor_blocks(self.net.actor, z).numpy().astype(np.float64)
        return out[0] if x.ndim == 1 else out

    @staticmethod
    def env_from_dict(env: dict, *, source: str = "checkpoint") -> EnvConfig:
        """``EnvConfig`` from its ``asdict`` form (the reward weights a nested dict), as
        recorded in the checkpoint ``source``. Removed settings at their old defaults are
        dropped; a checkpoint that asks for a removed one raises ``CheckpointError``."""
        env = drop_removed(env, source=source, where="env")
        env["weights"] = RewardWeights(**env.get("weights", {}))
        return EnvConfig(**env)

    def save(self, path: str | Path) -> None:
        """The actor's weights, the statistics (as float64 tensors), the environment and
        ``info`` to ``path``, as tensors and plain data (``controller.files.save_plain``)."""
        actor = {k: v.clone() for k, v in self.net.state_dict().items() if not k.startswith("critic.")}
        save_plain({"kind": "evo-design controller", "describe": self.net.describe(), "actor": actor,
                    "obs_norm": self.norm.state_dict(), "env": asdict(self.env), "info": self.info},
                   path)

    @classmethod
    def load(cls, path: str | Path = SHIPPED) -> "Controller":
        path = Path(path)
        st = read_checkpoint(path)
        if is_training_state(st):
            return from_training_state(st, source=str(path))
        if not isinstance(st, dict) or st.get("kind") != "evo-design controller":
            raise CheckpointError(f"{path}: not an evo-design controller checkpoint")
        try:
            net = ActorCritic.from_description(st["describe"])
            missing = net.load_state_dict(st["actor"], strict=False).missing_keys
            norm = ObsNormalizer(net.obs_dim)
            norm.load_state_dict(st["obs_norm"])
            info = dict(st["info"])
        except (KeyError, TypeError, ValueError, RuntimeError) as err:
            raise CheckpointError(f"{path}: a controller checkpoint with missing or malformed "
                                  f"entries ({type(err).__name__}: {err})") from None
        if any(not k.startswith("critic.") for k in missing):
            raise CheckpointError(f"{path}: actor weights missing: {missing[:3]}")
        if norm.mean.shape != (net.obs_dim,) or norm.var.shape != (net.obs_dim,):
            raise CheckpointError(f"{path}: observation statistics of shape {norm.mean.shape}, "
                                  f"the network reads {net.obs_dim} numbers")
        return cls(net=net, norm=norm, env=Controller.env_from_dict(st["env"], source=str(path)),
                   info=info)


def lineage_info(lineage: list[dict], samples: int, hours: float) -> dict:
    """``lineage`` (the runs this one started from, oldest first: source, samples, hours) and
    the totals over it and this run: what the controller cost from scratch."""
    return {"lineage": list(lineage), "samples_total": int(samples + sum(r["samples"] for r in lineage)),
            "hours_total": float(hours + sum(r["hours"] for r in lineage))}


def lineage_of(ctrl: Controller, source: str) -> list[dict]:
    """The lineage a run warm-started from ``ctrl`` carries: ``ctrl``'s own, then ``ctrl``. A
    mean of checkpoints (``controller.train.averaging``) is one entry holding what its members cost
    together (its ``samples_total``): its own ``lineage`` is only its last member's."""
    info = ctrl.info
    if "averaged_from" in info:
        return [{"source": f"{source} (mean of {len(info['averaged_from'])} checkpoints)",
                 "samples": int(info["samples_total"]), "hours": float(info["hours_total"])}]
    return [*info.get("lineage", []), {"source": source, "samples": int(info.get("samples", 0)),
                                       "hours": float(info.get("hours", 0.0))}]


def read_checkpoint(path: Path) -> object:
    """What ``torch.save`` wrote to ``path``, read as tensors and plain data without running
    code (``controller.files.read_plain``); a ``CheckpointError`` naming the file if it is
    missing, unreadable, of the old format (with the command that converts it) or needs more."""
    return read_plain(path, what="controller checkpoint", error=CheckpointError,
                      unreadable="not a readable checkpoint")


def is_training_state(st: object) -> bool:
    """Whether ``st`` is a training checkpoint (``controller.train.ppo.Trainer.state_dict``)."""
    return isinstance(st, dict) and "net" in st and "describe" in st and "config" in st


def from_training_state(st: dict, *, source: str, record: dict | None = None) -> Controller:
    """The controller of a training checkpoint: the whole network's actor, its statistics,
    and ``record``, the environment and ``info`` of the controller (default: the ones the
    trainer recorded beside them, ``controller.train.export.controller_record``)."""
    record = record or st.get("controller")
    if record is None:
        raise CheckpointError(
            f"{source}: a training checkpoint written before training states recorded their "
            "controller; export it first (controller.train.export.export_controller, or "
            "scripts/train_controller.py --out DIR --resume --export FILE)")
    try:
        net = ActorCritic.from_description(st["describe"])
        net.load_state_dict(st["net"])
        norm = ObsNormalizer(net.obs_dim)
        norm.load_state_dict(st["obs_norm"])
        env, info = record["env"], {**record["info"], "source": source}
    except (KeyError, TypeError, ValueError, RuntimeError) as err:
        raise CheckpointError(f"{source}: a training checkpoint with missing or malformed "
                              f"entries ({type(err).__name__}: {err})") from None
    return Controller(net=net, norm=norm, env=Controller.env_from_dict(env, source=source),
                      info=info)
