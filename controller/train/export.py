"""From a training checkpoint to the controller it trains: what the trainer records beside its
optimiser state (``controller_record``, read by ``controller.checkpoint.Controller.load``) and
the small shipped checkpoint (``export_controller``: actor, statistics, environment, info)."""
from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path

from controller.checkpoint import (SHIPPED, Controller, from_training_state, is_training_state,
                                   lineage_info, read_checkpoint)
from controller.policy import swap_rfc_head
from controller.sim.rewards import RewardWeights
from controller.train.config import TrainConfig


def controller_record(st: dict, *, source: str = "training state") -> dict:
    """The environment (``asdict`` of its ``EnvConfig``) and ``info`` (motions, split, samples
    per stage, hours, lineage, config) of the controller in a training state ``st``
    (``Trainer.state_dict`` without its ``controller`` entry), read from ``source``."""
    config = TrainConfig.from_dict(st["config"], source=source)
    stages = config.stage_list()
    stage = stages[min(st["stage"], len(stages) - 1)]
    done = st["stage_samples"] if st["stage"] < len(stages) else stage.samples  # a finished run: its last stage's end
    info = {"motions": list(config.motions), "mirrored": config.mirrored,
            "clean_contacts": config.clean_contacts,
            "split": st["split"], "train_clips": st["names"], "samples": st["samples"],
            "samples_per_stage": {f"{i}:{s.rfc}": n for i, (s, n) in
                                  enumerate(zip(stages, st["samples_per_stage"]))},
            "hours": st["wall_seconds"] / 3600.0, "iteration": st["iteration"],
            "stage": st["stage"], "assist_at_export": stage.assist(done),
            "config": st["config"]}
    info["train_reward"] = {"w_rfc": config.w_rfc,
                            "k_rfc": stage.k_rfc(done, config.k_rfc)}
    info.update(lineage_info(st.get("lineage", []), st["samples"], info["hours"]))
    # the controller is judged (controller eval, the design search's returns) by the paper's
    # reward whatever residual penalty it trained under: returns stay comparable
    env = replace(config.env_config(stage.rfc), weights=RewardWeights())
    return {"env": asdict(env), "info": info}


def load_training_state(path: str | Path) -> Controller:
    """The controller of a training checkpoint, also of one written before training states
    recorded it (``controller_record`` computes it from the state's config then); a shipped
    checkpoint loads as it is."""
    path = Path(path)
    st = read_checkpoint(path)
    if not is_training_state(st):
        return Controller.load(path)
    return from_training_state(st, source=str(path), record=st.get("controller") or controller_record(st, source=str(path)))


def export_controller(training_checkpoint: str | Path, out: str | Path = SHIPPED, *,
                      lineage: list[dict] | None = None, rfc: str | None = None) -> Path:
    """Write the small shipped checkpoint (actor, statistics, config) from a training one;
    ``lineage`` replaces the recorded one (for runs that started before it was recorded);
    ``rfc`` re-heads the actor for another RFC mode, keeping the blocks the modes share."""
    ctrl = load_training_state(training_checkpoint)
    if rfc is not None and rfc != ctrl.rfc:
        ctrl.net = swap_rfc_head(ctrl.net, rfc, old_rfc=ctrl.rfc)
        ctrl.info["exported_from_rfc"] = ctrl.rfc
        ctrl.env = replace(ctrl.env, rfc=rfc)
    if lineage is not None:
        ctrl.info.update(lineage_info(lineage, ctrl.info["samples"], ctrl.info["hours"]))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    ctrl.save(out)
    return out
