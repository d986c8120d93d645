"""``pdhp-lab sweep SPEC --out DIR [--workers N] [--resume] [--ray [ADDRESS]]``."""
from __future__ import annotations

import sys

__all__ = ["sweep_command"]


def sweep_command(args) -> int:
    from ..errors import UserError as CliError
    from ..outdirs import make_folder, out_folder
    from ..progress import Progress
    from .engine import SweepError, check_ray_address, run_sweep
    from .spec import SpecError, load_spec

    try:
        spec = load_spec(args.spec)
    except SpecError as exc:
        raise CliError(str(exc)) from None
    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise CliError(f"--workers must be 1..1024, got {args.workers}")
    out = out_folder(args.out, "sweep")
    if args.ray:
        try:
            check_ray_address(args.ray)
        except SweepError as exc:
            raise CliError(str(exc)) from None
    make_folder(out)
    n = len(spec.cells_list())
    runs = sum(len(spec.seed_list(m)) for m in spec.methods) * (n // len(spec.methods))
    print(f"sweep {spec.name}: {n} cells ({runs} runs) on {spec.base_name}, engine "
          f"{'ray' if args.ray is not None else 'local'} -> {args.out}", file=sys.stderr)
    resume = f"pdhp-lab sweep {args.spec} --out {args.out} --resume"
    try:
        run = run_sweep(spec, out, workers=args.workers, resume=args.resume, ray=args.ray,
                        progress=Progress(quiet=args.quiet))
    except (SweepError, SpecError) as exc:
        raise CliError(str(exc)) from None
    except KeyboardInterrupt:        # (while the summary and figures were written: results.csv is whole)
        print(f"pdhp-lab sweep: interrupted; continue with: {resume}", file=sys.stderr)
        return 130
    done = f"{run.cells_done}/{run.cells_total} cells"
    if run.resumed:
        done += f" ({run.resumed} from an earlier run)"
    if run.cells_failed:
        done += f", {run.cells_failed} failed (their error is in results.csv)"
    print(f"{spec.name}: {done} in {run.elapsed_s:.1f} s; wrote {out / 'results.csv'}, {out / 'summary.csv'}, "
          f"{out / 'figures'}/")
    if run.interrupted:
        print(f"pdhp-lab sweep: interrupted; continue with: {resume}", file=sys.stderr)
        return 130
    return 0
