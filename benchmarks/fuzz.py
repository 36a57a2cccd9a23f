"""The property-based suites of tests/test_properties.py at scale, without pytest (issue #13).

    python benchmarks/fuzz.py --examples 5000 [--seed 0] [--out out/fuzz.json] [--only NAME ...]

The same strategies and checks (tests/fuzzing.py): for each loader `--examples` valid values,
each round-tripped and then mutated once (NaN, inf, wrong types, out-of-range numbers, missing
and unknown keys, tables replaced by scalars, truncated or spliced text, random bytes and text, a
100 MB file, …) and read by every reader of its format, plus the five fixed bad files; the CLI
(`main(argv)` in-process, flights stubbed: see tests/test_properties.py) on `--examples` generated
argument lists; and MPPI (K = 64), SE(3) and MPC in safe mode on `--examples` hostile 13-vector
states each (one controller per type takes the whole stream). Prints one table; exit status 1
when anything failed: a valid value refused or read back different, a mutation giving another
exception than ValueError or a ValueError not naming its file and field, a NaN accepted, the
100 MB file read, a CLI exit other than 0 / 2, more than three lines or a traceback on stderr, a
non-finite or out-of-limit command, an exception out of `step`.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

import fuzzing as fz  # noqa: E402
from hypothesis import HealthCheck, Phase, given, settings  # noqa: E402
from hypothesis import seed as hseed  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


def _run(examples: int, seed: int, strategy, check) -> None:
    """`check(value)` on `examples` values of `strategy` (generation only: no shrinking; the checks
    count their failures instead of raising)."""

    @hseed(seed)
    @settings(max_examples=examples, database=None, deadline=None, phases=[Phase.generate], print_blob=False,
              suppress_health_check=list(HealthCheck))
    @given(strategy)
    def run(value):
        check(value)

    run()


def fuzz_loader(loader: fz.Loader, examples: int, seed: int) -> float:
    t0 = time.perf_counter()
    mutate = loader.mutate or fz.toml_mutation

    def check(data):
        value = data.draw(loader.valid)
        fz.check_valid(loader, value)
        fz.check_mutation(loader, data.draw(mutate(loader, value)))

    _run(examples, seed, st.data(), check)
    for kind in fz.FIXED:
        fz.check_mutation(loader, fz.fixed_mutation(loader, kind))
    return time.perf_counter() - t0


def fuzz_cli(examples: int, seed: int) -> float:
    t0 = time.perf_counter()
    _run(examples, seed, fz.cli_argv(), fz.check_cli)
    return time.perf_counter() - t0


def fuzz_controllers(examples: int, seed: int, K: int) -> dict[str, float]:
    import itertools

    import quadmppi as qm

    traj = qm.trajectories.get("circle")
    x0 = traj.sample([0.0]).state[0].copy()
    out = {}
    for name, ctrl in fz.hostile_controllers(K).items():
        t0 = time.perf_counter()
        ctrl.reset(x0.copy(), 0.0)
        clock = itertools.count(1)
        _run(examples, seed, fz.hostile_states(x0), lambda x: fz.check_command(name, ctrl, 0.01 * next(clock), x, traj))
        out[name] = time.perf_counter() - t0
    return out


def _row(cells, widths):
    return "  ".join(f"{c:>{w}}" if i else f"{c:<{w}}" for i, (c, w) in enumerate(zip(cells, widths)))


def report(times: dict[str, float]) -> list[str]:
    lines = ["valid r/t: valid values read back equal (text and files); bad inputs: mutations and the 5 fixed "
             "bad files, each read by every reader of the format; ValueError: refused by all, naming the file "
             "and field; still valid: read (a value in range, a key with a default); other exc., misnamed "
             "(a ValueError not naming them, a NaN read, the 100 MB file read): counted per reader", ""]
    head = ("loader", "examples", "valid r/t", "bad inputs", "ValueError", "still valid", "other exc.", "misnamed",
            "tracebacks", "s")
    w = (28, 8, 9, 10, 10, 11, 10, 8, 10, 6)
    lines += [_row(head, w), "-" * (sum(w) + 2 * len(w))]
    for name, tally in fz.TALLY.items():
        if name.startswith("controller") or name == "CLI":
            continue
        bad = fz.BAD[name]
        lines.append(_row((name, tally["valid"] + tally["roundtrip"], tally["valid"], bad["generated"], bad["refused"],
                           bad["accepted"] + bad["partly"], tally["other"],
                           tally["misnamed"] + tally["nan_accepted"] + tally["slow"], tally["other"],
                           f"{times.get(name, 0):.0f}"), w))
    if "CLI" in fz.TALLY:
        c, b = fz.TALLY["CLI"], fz.BAD["CLI"]
        lines += ["", _row(("CLI", "argv", "exit 0", "reached", "exit 2", ">3 lines", "other exc.", "bad exit",
                            "tracebacks", "s"), w),
                  _row(("quadmppi main(argv)", b["generated"], c["accepted"], c["valid"], c["rejected"], c["lines"],
                        c["other"], c["exit"], c["traceback"] + c["other"], f"{times.get('CLI', 0):.0f}"), w)]
    ctrl = [n for n in fz.TALLY if n.startswith("controller")]
    if ctrl:
        hw = (28, 8, 8, 8, 12, 9, 28)
        lines += ["", _row(("controller (safe mode)", "steps", "NaN cmd", "limit", "exceptions", "s", "statuses"), hw)]
        for n in ctrl:
            t = fz.TALLY[n]
            steps = t["ok"] + t["nan"] + t["limit"] + t["raised"]
            statuses = ", ".join(f"{k[7:]} {v}" for k, v in sorted(t.items()) if k.startswith("status "))
            lines.append(_row((n.removeprefix("controller "), steps, t["nan"], t["limit"], t["raised"],
                               f"{times.get(n, 0):.0f}", statuses), hw))
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=int, default=5000, help="per loader, for the CLI and per controller")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="write the counts as JSON here")
    ap.add_argument("--K", type=int, default=64, help="MPPI's rollouts (default 64)")
    ap.add_argument("--only", nargs="+", default=None, metavar="NAME",
                    help="loaders whose name contains one of these; 'CLI', 'controllers'")
    args = ap.parse_args(argv)
    if args.examples < 1:
        ap.error("--examples must be >= 1")

    def wanted(name):
        return args.only is None or any(o.lower() in name.lower() for o in args.only)

    t0 = time.perf_counter()
    times: dict[str, float] = {}
    for loader in fz.loaders():
        if wanted(loader.name):
            times[loader.name] = fuzz_loader(loader, args.examples, args.seed)
            print(f"{loader.name}: {times[loader.name]:.0f} s", file=sys.stderr, flush=True)
    if wanted("CLI"):
        times["CLI"] = fuzz_cli(args.examples, args.seed)
        print(f"CLI: {times['CLI']:.0f} s", file=sys.stderr, flush=True)
    if wanted("controllers"):
        for name, s in fuzz_controllers(args.examples, args.seed, args.K).items():
            times[f"controller {name}"] = s
    wall = time.perf_counter() - t0
    lines = report(times)
    total, refused, failed = fz.bad_inputs("generated"), fz.bad_inputs("refused"), fz.failures()
    lines += ["", f"{total} bad inputs generated (loaders and CLI), {refused} refused; {failed} failures; "
                  f"seed {args.seed}, {args.examples} examples each; {wall:.0f} s"]
    print("\n".join(lines))
    seen = set()
    for f in fz.FAILURES:
        head = f.split("\n")[0][:200]
        if head not in seen and len(seen) < 20:
            seen.add(head)
            print("FAILURE", f[:3000], file=sys.stderr)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({
            "examples": args.examples, "seed": args.seed, "K": args.K, "wall_s": wall, "machine": platform.processor()
            or platform.machine(), "cpus": os.cpu_count(), "python": platform.python_version(),
            "bad_inputs": total, "refused": refused, "failures": failed, "tally": fz.TALLY, "bad": fz.BAD,
            "kinds": fz.KINDS, "times_s": times, "first_failures": fz.FAILURES[:20]}, indent=1, default=dict) + "\n")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
