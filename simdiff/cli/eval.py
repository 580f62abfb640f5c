"""``simdiff-eval``: the paper's evaluation of a model on the built-in test split, as a Markdown report with plots.

Examples:
  simdiff-eval --quick                                   # CI sizes, the bundled default model, docs/eval/quick
  simdiff-eval --out docs/eval/full                      # full sizes (59 min on 2 AVX2 cores, 2 workers)
  simdiff-eval --out /tmp/eval --categorical none        # without the binary variant's Table 1 rows
  simdiff-eval --model runs/adapters/model.pt --samples 96 --replications 3 --out /tmp/eval
  simdiff-eval --model simdiff-small --data /path/to/HumanML3D --out eval_hml3d
  simdiff-eval --from-results docs/eval/quick/results.json --out docs/eval/quick   # re-render only
  simdiff-eval --out docs/eval/full --resume             # go on after an interruption (keeps finished rows)

Writes OUT/README.md (Table 1 and 2 analogues beside the paper's rows, environment-response plots, inference
time as side-by-side ratios, every target of the bundled-model issue with its gap and cause), the PNG plots and
OUT/results.json. Timings are medians of repeats in one run; read them as ratios.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import shlex
import shutil
import sys
from pathlib import Path
from typing import Any

from simdiff.cli.arguments import positive_int
from simdiff.model_registry import DEFAULT_CATEGORICAL, available_models

#: Where a run keeps its finished rows and sections until the report is written (``--resume`` goes on from them).
PARTS_DIR = ".partial"


def categorical_model(model: str | None, categorical: str | None) -> str | None:
    """The ``--categorical`` model to evaluate beside ``--model``: as given ('none': none), else the bundled
    default's binary variant when the model is the bundled default (None) and that variant is installed."""
    if categorical is not None:
        return None if categorical.lower() == "none" else categorical
    return DEFAULT_CATEGORICAL if model is None and DEFAULT_CATEGORICAL in available_models() else None


def _model(args: argparse.Namespace, log: logging.Logger) -> Any:
    """The model to evaluate: its name or path as given, or, for a checkpoint with no stats of its own (an official
    MDM file), loaded with --stats-dir, else the stats beside it, else the evaluation data's, which is what MDM
    normalises with. (A name keeps the report's first-sample timing, which loads the model afresh.)"""
    from simdiff.errors import MissingAssetError
    from simdiff.generation import load_model

    if args.stats_dir:
        return load_model(args.model, stats_dir=args.stats_dir)
    try:
        load_model(args.model)  # cached: run_evaluation takes this same load
        return args.model
    except MissingAssetError as exc:
        data = Path(args.data)
        if "normalisation stats" not in str(exc) or not (data / "Mean.npy").is_file():
            raise
        log.info("%s carries no normalisation stats: using %s's Mean.npy/Std.npy", args.model, data)
        return load_model(args.model, stats_dir=data)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="simdiff-eval", description=__doc__.split("\n")[0],
                                epilog=__doc__.split("\n", 2)[2], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", help="bundled model name or checkpoint path (default: the bundled default)")
    p.add_argument("--categorical", metavar="MODEL",
                   help="a categorical (binary-setting) model whose SimDiff rows join Table 1 on the same draws "
                        f"(default: {DEFAULT_CATEGORICAL} when --model is not given, else none; 'none': no such "
                        "rows)")
    p.add_argument("--data", default="datasets/library", help="HumanML3D-format folder with a test split")
    p.add_argument("--stats-dir", metavar="DIR",
                   help="Mean.npy/Std.npy for a checkpoint that carries none (an official MDM file; default: those "
                        "beside it, else --data's)")
    p.add_argument("--evaluator", metavar="DIR",
                   help="text-motion evaluator files: finest.tar, glove/ (our_vab_data.npy, our_vab_words.pkl, "
                        "our_vab_idx.pkl), t2m_mean.npy, t2m_std.npy, e.g. the official T2M release (default: bundled)")
    p.add_argument("--out", help="report folder (default: docs/eval/quick with --quick, else docs/eval/full)")
    p.add_argument("--quick", action="store_true", help="CI sizes: ddim50 only, 32 samples, 1 replication")
    p.add_argument("--samples", type=int, help="text-motion samples per replication (a multiple of 32)")
    p.add_argument("--replications", type=int, help="replications of the ddim50 rows")
    p.add_argument("--projection-mode", choices=("fast", "quality"), help="physics controller mode (default fast)")
    p.add_argument("--alphas", help="comma-separated adapter scales for Table 2 (default: the paper's 0.01..1.0; "
                                    "--quick: 0.1,0.5,1)")
    p.add_argument("--guidance", type=float,
                   help="classifier-free guidance scale of every model (default: each model's own default)")
    p.add_argument("--split", default="test", help="dataset split to evaluate on (val: to choose alpha)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--resume", action="store_true",
                   help="go on from the parts an interrupted run of the same evaluation left in OUT/.partial")
    p.add_argument("--from-results", metavar="JSON", help="re-render OUT from a results.json; measure nothing")
    p.add_argument("--threads", type=positive_int, default=1,
                   help="torch CPU threads per process (1: steadiest); the timing section gives every method all cores")
    p.add_argument("--workers", type=positive_int,
                   help="processes to sample and project in (default: one per --threads cores; 1: all in this one)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    # Before torch loads: OpenMP spin-waiting makes sampling 5-20x slower under CPU contention (see simdiff-export).
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    import torch

    from simdiff.errors import SimDiffError
    from simdiff.evaluation.protocol import EvalConfig, run_evaluation
    from simdiff.evaluation.report import write_report

    torch.set_num_threads(args.threads)
    overrides = {k: v for k, v in (("samples", args.samples), ("replications", args.replications),
                                   ("projection_mode", args.projection_mode), ("seed", args.seed),
                                   ("split", args.split), ("guidance", args.guidance)) if v is not None}
    log = logging.getLogger("simdiff.eval")
    if args.alphas:
        try:
            overrides["alphas"] = tuple(float(a) for a in args.alphas.split(","))
        except ValueError:
            print(f"simdiff-eval: --alphas: expected comma-separated numbers, got {args.alphas!r}", file=sys.stderr)
            return 2
    try:
        out = args.out or ("docs/eval/quick" if args.quick else "docs/eval/full")
        parts = Path(out) / PARTS_DIR
        if args.from_results:
            from simdiff.evaluation.protocol import EvalResults

            results = EvalResults.from_dict(json.loads(Path(args.from_results).read_text()))
        else:
            config = EvalConfig.quick(**overrides) if args.quick else EvalConfig.full(**overrides)
            from simdiff.evaluation.parallel import default_processes

            workers = args.workers if args.workers is not None else default_processes(args.threads)
            evaluator = None
            if args.evaluator:
                from simdiff.evaluation.evaluator import EvaluatorFiles, load_evaluator

                evaluator = load_evaluator(EvaluatorFiles.in_folder(args.evaluator))
            results = run_evaluation(_model(args, log), args.data, config, evaluator=evaluator, progress=log.info,
                                     parts=parts, resume=args.resume, workers=workers,
                                     categorical=categorical_model(args.model, args.categorical))
        command = ("simdiff-eval " + shlex.join(argv if argv is not None else sys.argv[1:])).strip()
        if args.from_results:
            command = results.machine.get("command", "simdiff-eval") + " (re-rendered by " + command + ")"
        else:
            results.machine["command"] = command
        path = write_report(results, out, command=command)
        if not args.from_results:
            shutil.rmtree(parts, ignore_errors=True)  # the report holds it all now
    except SimDiffError as exc:
        print(f"simdiff-eval: {exc}", file=sys.stderr)
        return 2
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
