"""Train the amortised design model (``evo_design.amortised``) over the library's training split,
with the frozen controller as the judge.

Every field of ``DesignModelConfig`` is an option (``--designs-per-clip 8``). The training
clips are the library's training split (unmirrored, scene clips out; the validation and test
splits are never trained on), less ``--holdout`` names (clips kept out to measure the model on,
e.g. the ones the base body fails). Long runs: start in the background, ``--resume`` continues
from ``OUT/state.pt`` exactly; ``--export FILE`` copies the model there at the end.

    python scripts/train_design_model.py --out runs/design_model --updates 200
    python scripts/train_design_model.py --out runs/design_model --resume --export data/design_model/model.pt
"""
from __future__ import annotations

import argparse
import dataclasses
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bodies.errors import InputError  # noqa: E402
from controller.checkpoint import SHIPPED  # noqa: E402
from evo_design.amortised.train import DesignModelConfig, ModelTrainer  # noqa: E402


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", default="runs/design_model", help="run folder")
    p.add_argument("--resume", action="store_true", help="continue from OUT/state.pt")
    p.add_argument("--max-updates", type=int, default=None, help="stop after this many more")
    p.add_argument("--export", default=None, metavar="FILE", help="copy the model here at the end")
    p.add_argument("--checkpoint", default=str(SHIPPED), help="the frozen controller")
    p.add_argument("--jobs", type=int, default=2, help="evaluator worker processes")
    p.add_argument("--library", default=None, metavar="DIR",
                   help="motion library (default: the controller's training library)")
    p.add_argument("--holdout", nargs="*", default=[], metavar="NAME",
                   help="training-split clips kept out of training")
    p.add_argument("--limit", type=int, default=None, help="train on the first N clips only")
    for f in dataclasses.fields(DesignModelConfig):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        flag = "--" + f.name.replace("_", "-")
        if isinstance(default, bool):
            p.add_argument(flag, type=lambda s: s.lower() in ("1", "true", "yes"), default=default)
        elif isinstance(default, list):
            p.add_argument(flag, type=int, nargs="+", default=default)
        else:
            p.add_argument(flag, type=type(default), default=default)
    return p


def training_clips(info: dict, *, library: str | None, holdout: list[str],
                   limit: int | None) -> list:
    """The library's training-split clips, unmirrored, scene clips out, less ``holdout``."""
    from evo_design.targets import search_library
    lib = search_library(info, library)
    names = [n for n in lib.names("train") if not lib[n].mirrored and n not in set(holdout)]
    missing = sorted(set(holdout) - set(lib.names()))
    if missing:
        raise SystemExit(f"--holdout: no such clips in the library: {', '.join(missing)}")
    clips = [lib[n] for n in names]
    return clips[:limit] if limit else clips


def main(argv: list[str] | None = None) -> None:
    args = _parser().parse_args(argv)
    from evo_design.evaluator import Evaluator, EvaluatorConfig, ResultStore
    config = DesignModelConfig(**{f.name: getattr(args, f.name)
                                  for f in dataclasses.fields(DesignModelConfig)})
    out = Path(args.out)
    with Evaluator(EvaluatorConfig(checkpoint=args.checkpoint, jobs=args.jobs),
                   store=ResultStore(out / "evaluations.jsonl")) as ev:
        clips = training_clips(ev.controller_info, library=args.library, holdout=args.holdout,
                               limit=args.limit)
        print(f"training the design model on {len(clips)} clips "
              f"({len(args.holdout)} held out)", flush=True)
        from evo_design.search.common import checkpoint_digest
        info = {"checkpoint": str(args.checkpoint),
                "checkpoint_sha256": checkpoint_digest(args.checkpoint),
                "holdout": list(args.holdout)}
        trainer = ModelTrainer(clips, evaluator=ev, config=config, out=out, resume=args.resume,
                               info=info, log=lambda s: print(s, flush=True))
        trainer.run(max_updates=args.max_updates)
    if args.export:
        Path(args.export).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(out / "model.pt", args.export)
        print(f"wrote {args.export}")


if __name__ == "__main__":
    try:
        main()
    except InputError as err:       # bad input (a refused state or controller, ...): as the CLI does
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
