"""Train the universal, body-conditioned imitation controller with PPO (``controller.train.ppo``).

Every field of ``TrainConfig`` is an option (``--steps-per-env 256``); ``--config FILE.json``
loads a file of them first (the command line wins). Long runs: start in the background,
``--resume`` continues from ``OUT/checkpoint.pt`` exactly; ``--export FILE`` writes the small
shipped checkpoint (actor, statistics, config) at the end.

    python scripts/train_controller.py --out runs/controller --stages all:1.5e6,foot:8.5e6
    python scripts/train_controller.py --out runs/controller --resume --export data/controller/controller.pt
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bodies.errors import InputError  # noqa: E402
from controller.checkpoint import drop_removed, read_checkpoint  # noqa: E402
from controller.train.export import export_controller  # noqa: E402
from controller.train.config import TrainConfig  # noqa: E402
from controller.train.ppo import Trainer  # noqa: E402


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--config", help="JSON file of TrainConfig fields")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    p.add_argument("--max-minutes", type=float, default=None, help="stop (and checkpoint) after this")
    p.add_argument("--max-iterations", type=int, default=None)
    p.add_argument("--export", default=None, help="write the shipped controller here at the end")
    p.add_argument("--init", default=None, metavar="FILE",
                   help="a new run starting from this controller's policy (e.g. the shipped one)")
    for f in dataclasses.fields(TrainConfig):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        flag = "--" + f.name.replace("_", "-")
        if isinstance(default, bool):
            p.add_argument(flag, type=lambda s: s.lower() in ("1", "true", "yes"), default=None,
                           help=f"true/false (default {default})")
        elif isinstance(default, list):
            kind = type(default[0]) if default else str
            p.add_argument(flag, type=kind, nargs="*", default=None, help=f"(default {default})")
        else:
            kind = float if isinstance(default, float) else int if isinstance(default, int) else str
            p.add_argument(flag, type=kind, default=None, help=f"(default {default})")
    return p


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    values: dict = {}
    if args.config:
        values.update(drop_removed(json.loads(Path(args.config).read_text()), source=args.config,
                                   where="config"))
        unknown = set(values) - {f.name for f in dataclasses.fields(TrainConfig)}
        if unknown:
            raise SystemExit(f"{args.config}: unknown TrainConfig fields {sorted(unknown)}")
    for f in dataclasses.fields(TrainConfig):
        v = getattr(args, f.name)
        if v is not None:
            values[f.name] = v
    return TrainConfig(**values)


def main(argv: list[str] | None = None) -> None:
    args = _parser().parse_args(argv)
    config = config_from_args(args)
    if args.resume and (Path(config.out) / "checkpoint.pt").exists():
        path = Path(config.out) / "checkpoint.pt"
        saved = read_checkpoint(path)["config"]           # tensors and plain data only
        given = {f.name for f in dataclasses.fields(TrainConfig) if getattr(args, f.name) is not None}
        config = TrainConfig.from_dict({**saved, **{k: getattr(config, k) for k in given}},
                                       source=str(path))
    Path(config.out).mkdir(parents=True, exist_ok=True)
    (Path(config.out) / "config.json").write_text(json.dumps(dataclasses.asdict(config), indent=2))
    with Trainer(config, resume=args.resume, init=args.init) as trainer:
        trainer.run(max_iterations=args.max_iterations, max_minutes=args.max_minutes)
    if args.export:
        print(f"wrote {export_controller(trainer.ckpt_path, args.export)}")


if __name__ == "__main__":
    try:
        main()
    except InputError as err:       # bad input (a refused checkpoint, ...): as the CLI does
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
