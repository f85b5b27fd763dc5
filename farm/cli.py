"""``farm``: run the headless batch over a folder of photos on Slurm or an Open Job Description farm.

    farm plan    --input DIR --output OUT [--chunk 8] [--replan] [batch options ...]
    farm slurm   --output OUT [plan options] [--partition P] [--time 2:00:00] [--cpus-per-task 4] [--mem 8G]
                 [--concurrency 20] [--sbatch=--account=x ...] [--blender EXE] [--python PY] [--wait] [--no-submit]
    farm openjd  --output OUT [plan options] [--blender EXE] [--python PY]
    farm task    --output OUT --chunk I [--blender EXE] [--input DIR] [--threads N]
    farm collect --output OUT
    farm status  --output OUT

Batch options (``--format``, ``--texture``, ``--mocap``, ... : see batch.py) follow the plan options and are
passed to every task unchanged. Exit codes: 0 ok, 1 some photos failed (task, slurm --wait), 2 bad input.
"""

import argparse
import importlib.util
import os
import sys

from . import manifest as mf
from .blender import BATCH_SCRIPT, default_blender
from .errors import FarmError

PLAN_COMMANDS = ("plan", "slurm", "openjd")


class _Parser(argparse.ArgumentParser):
    def __init__(self, *a, **kw):
        kw.setdefault("allow_abbrev", False)  # never take a batch option for an abbreviated farm option
        super().__init__(*a, **kw)


def _positive(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value}: give at least 1")
    return value


def _parser():
    ap = _Parser(prog="farm", description="Farm batches of Character from Photo (Slurm, Open Job Description).")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def plan_options(p, required):
        p.add_argument("--input", required=required, help="the folder of photos (planned again if given)")
        p.add_argument("--chunk", type=_positive, default=8, help="photos per task (default 8)")
        p.add_argument("--replan", action="store_true", help="replace a plan made with other options")

    def runner_options(p):
        p.add_argument("--blender", default=default_blender(),
                       help="the nodes' Blender executable, or a command taking the batch's arguments "
                            "(default: %(default)s)")
        p.add_argument("--python", default=None, help="the Python 3.9+ that runs the farm tool on the nodes "
                                                      "(default: this one, %s)" % sys.executable)

    p = sub.add_parser("plan", help="split a folder of photos into a manifest of chunks")
    p.add_argument("--output", required=True)
    plan_options(p, True)

    p = sub.add_parser("slurm", help="write the sbatch job-array script and submit it, with a collect job")
    p.add_argument("--output", required=True)
    plan_options(p, False)
    runner_options(p)
    p.add_argument("--partition", default="")
    p.add_argument("--time", default="", help="time limit per task (sbatch --time)")
    p.add_argument("--cpus-per-task", type=_positive, default=None, help="also the batch's --threads")
    p.add_argument("--mem", default="", help="memory per task (sbatch --mem, e.g. 8G)")
    p.add_argument("--concurrency", type=_positive, default=0, help="at most this many tasks at once (%%N)")
    p.add_argument("--sbatch", action="append", default=[], metavar="OPTION",
                   help="an extra #SBATCH line, e.g. --sbatch=--account=myproject (repeatable)")
    p.add_argument("--job-name", default="charphoto")
    p.add_argument("--all", action="store_true", help="submit every chunk, complete ones too")
    p.add_argument("--wait", action="store_true", help="return when the tasks and the summary are done")
    p.add_argument("--no-submit", action="store_true", help="write the scripts only")

    p = sub.add_parser("openjd", help="write an Open Job Description job template for the plan")
    p.add_argument("--output", required=True)
    plan_options(p, False)
    runner_options(p)

    p = sub.add_parser("task", help="run the batch on one chunk (what each farm task runs)")
    p.add_argument("--output", required=True)
    p.add_argument("--chunk", type=int, required=True)
    p.add_argument("--blender", default=default_blender())
    p.add_argument("--input", default=None, help="the photo folder as this node sees it (default: the plan's)")
    p.add_argument("--threads", type=_positive, default=None, help="the batch's --threads unless the plan sets it")

    for name, what in (("collect", "write summary.csv and summary.json"),
                       ("status", "say what is done, running, failed and left")):
        p = sub.add_parser(name, help=what)
        p.add_argument("--output", required=True)
    return ap


def _check_batch_args(batch_args, input_dir, out):
    """Run the batch's own argument parser on the options (it imports no bpy), so a typo fails at planning,
    not on 10,000 nodes. Skipped when batch.py cannot be loaded here."""
    try:
        spec = importlib.util.spec_from_file_location("_charphoto_batch_args", BATCH_SCRIPT)
        batch = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(batch)
    except Exception:  # batch.py elsewhere than beside farm/: the tasks will say it
        return
    try:
        batch.parse_args(["batch.py", "--", "--input", input_dir, "--output", out, *batch_args])
    except SystemExit:
        raise FarmError("batch options: see batch.py --help") from None
    except Exception as err:
        raise FarmError(f"batch option: {err}") from None


def _plan(args, batch_args):
    """The manifest: planned from --input when given, else the existing plan in --output."""
    out = os.path.abspath(args.output)
    if args.input is None:
        if batch_args:
            raise FarmError(f"{' '.join(batch_args)}: batch options need --input (they are part of the plan)")
        return mf.load(out)
    _check_batch_args(batch_args, args.input, out)
    m = mf.build(args.input, out, args.chunk, batch_args)
    what = mf.save(m, replan=args.replan)
    left = sum(1 for names in m["chunks"] for n in names if not mf.result_complete(out, n, m["formats"]))
    print(f"farm: plan {what}: {m['photos']} photo(s) in {len(m['chunks'])} chunk(s) of {m['chunk_size']}, "
          f"{left} without a complete result -> {mf.manifest_path(out)}", flush=True)
    return m


def run(argv):
    ap = _parser()
    args, extra = ap.parse_known_args(argv)
    if extra and args.command not in PLAN_COMMANDS:
        ap.error(f"unrecognized arguments: {' '.join(extra)}")
    if args.command in PLAN_COMMANDS:
        m = _plan(args, extra)
        if args.command == "slurm":
            from . import slurm
            slurm.check_time(args.time)
            array_id, _ = slurm.submit(m, args)
            if args.wait and not args.no_submit:
                from .collect import counts, photo_rows
                c = counts(photo_rows(m))
                print(f"farm: {c['done']} done, {c['failed']} failed, {c['left'] + c['running']} left; summary "
                      f"{os.path.join(m['output'], 'summary.json')}", flush=True)
                return 0 if c["done"] == m["photos"] else 1
        elif args.command == "openjd":
            from .openjd import write_template
            path, params = write_template(m, args.blender, args.python)
            print(f"farm: wrote {path} ({len(m['chunks'])} task(s)) and its parameters; run it here with\n"
                  f"  openjd run {path} --job-param file://{params}\n"
                  "or submit it to your farm with the parameters set for your workers", flush=True)
        return 0
    if args.command == "task":
        from .task import run_task
        return run_task(args.output, args.chunk, args.blender, input_dir=args.input, threads=args.threads)
    from . import collect
    m = mf.load(args.output)
    if args.command == "status":
        text, _ = collect.status_text(m)
        print(text, flush=True)
        return 0
    s = collect.collect(m)
    c = s["counts"]
    print(f"farm: {c['done']} done, {c['failed']} failed, {c['left'] + c['running']} left of {m['photos']}; wrote "
          f"{os.path.join(m['output'], 'summary.csv')} and summary.json", flush=True)
    return 0


def main(argv=None):
    try:
        return run(sys.argv[1:] if argv is None else argv)
    except FarmError as err:
        print(f"farm: error: {err}", file=sys.stderr, flush=True)
        return 2
    except OSError as err:  # a folder that cannot be written, a full disk: the file and the reason
        where = f"{err.filename}: " if getattr(err, "filename", None) else ""
        print(f"farm: error: {where}{err.strerror or err}", file=sys.stderr, flush=True)
        return 2
    except KeyboardInterrupt:
        return 130
