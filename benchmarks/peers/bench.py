"""quadmppi against other MPPI libraries on the same quadrotor problem, in one run.

    python benchmarks/peers/bench.py [--iters 50] [--warmup 10]

The driver (this file without --part; standard library only) runs each part in its own
process, under the interpreter that has that peer installed, and merges what they report:

- part `torch` (`--torch-python`, default .venv-peers/bin/python): the agreement check of
  the torch model with quadmppi's (float64), then for each (K, N): quadmppi's
  `MPPIController.step`, pytorch-mppi float32, pytorch-mppi float64;
- part `jax` (`--jax-python`, default .venv-peers-jax/bin/python: jax-mppi needs
  Python >= 3.12), once per dtype: for each (K, N) quadmppi's step, then jax-mppi (jitted);
  the float64 process also runs the agreement check.

Each peer's ratio is against quadmppi timed in the same process, just before it, on the
same inputs. Writes results.json and results.md beside this file and prints the table.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
SIZES = ((896, 15), (8192, 15))
TARGET = 10.0


# -- parts (run inside a peer's interpreter) ---------------------------------------------
def part_torch(args) -> dict:
    import torch

    torch.set_num_threads(args.threads)
    import common
    import torch_peer

    out = {"part": "torch", "versions": common.versions("torch", "pytorch-mppi", "arm-pytorch-utilities"),
           "threads": {"torch": torch.get_num_threads(), "numba": _numba_threads()}}
    out["check"] = torch_peer.check(common.problem(*SIZES[0]))
    rows = []
    for K, N in args.sizes:
        base = common.time_quadmppi(K, N, args.iters, args.warmup)
        rows.append(base)
        for name, dt in (("float32", torch.float32), ("float64", torch.float64)):
            def make(veh, cfg, dt=dt):
                return torch_peer.TorchPeer(common.Problem.from_quadmppi(veh, cfg), veh, cfg, dt).step

            row = common.time_controller(make, K, N, args.iters, args.warmup)
            row.update(impl="pytorch-mppi", dtype=name, baseline_median_ms=base["median_ms"],
                       baseline_p99_ms=base["p99_ms"])
            rows.append(row)
            _progress(row)
    out["rows"] = rows
    return out


def part_jax(args) -> dict:
    import jax

    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    import common
    import jax_peer

    out = {"part": f"jax-{args.dtype}", "versions": common.versions("jax", "jaxlib", "jax-mppi"),
           "threads": {"numba": _numba_threads(), "jax_devices": [str(d) for d in jax.devices()]}}
    if args.dtype == "float64":
        veh, cfg = common.vehicle_config(*SIZES[0])
        out["check"] = jax_peer.check(common.problem(*SIZES[0]), veh, cfg)
    rows = []
    for K, N in args.sizes:
        base = common.time_quadmppi(K, N, args.iters, args.warmup)
        rows.append(base)

        def make(veh, cfg):
            return jax_peer.JaxPeer(common.Problem.from_quadmppi(veh, cfg), veh, cfg).step

        row = common.time_controller(make, K, N, args.iters, args.warmup)
        row.update(impl="jax-mppi", dtype=args.dtype, baseline_median_ms=base["median_ms"],
                   baseline_p99_ms=base["p99_ms"])
        rows.append(row)
        _progress(row)
    out["rows"] = rows
    return out


def _numba_threads():
    import numba

    return {"threads": numba.get_num_threads(), "layer": numba.config.THREADING_LAYER}


def _progress(row):
    print(f"  {row['impl']:<13} {row['dtype']:<8} K={row['K']:<5} N={row['N']:<3} "
          f"median {row['median_ms']:8.2f} ms  (quadmppi {row['baseline_median_ms']:.2f} ms)",
          file=sys.stderr, flush=True)


# -- driver --------------------------------------------------------------------------------
def run_part(python: str, part: list[str], args) -> tuple[dict | None, str | None]:
    """Run one part in `python`; (its report, None) or (None, why it failed)."""
    if not Path(python).exists():
        return None, f"{python} not found (the venv was not created: see run.sh's output)"
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "part.json"
        cmd = [python, str(Path(__file__)), *part, "--out", str(out), "--iters", str(args.iters),
               "--warmup", str(args.warmup), "--threads", str(args.threads),
               "--sizes", *(f"{K}x{N}" for K, N in args.sizes)]
        print("+ " + " ".join(cmd[1:]), file=sys.stderr, flush=True)
        p = subprocess.run(cmd, cwd=HERE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        sys.stderr.write(p.stderr[-4000:] if p.returncode else "".join(
            line + "\n" for line in p.stderr.splitlines() if line.startswith("  ")))
        if p.returncode != 0:
            tail = [line for line in p.stderr.strip().splitlines() if line.strip()][-1:] or ["(no output)"]
            return None, f"exit status {p.returncode}: {tail[0]}"
        return json.loads(out.read_text()), None


def cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor()


def table(rows: list[dict]) -> list[str]:
    head = ("| peer | dtype | K | N | median ms | p99 ms | quadmppi median ms (same process) "
            "| ratio peer/quadmppi (median) | ratio (p99) |")
    lines = [head, "|" + "---|" * 9]
    for r in rows:
        if r["impl"] == "quadmppi":
            ratio = ratio99 = "1 (baseline)"
            base = f"{r['median_ms']:.2f}"
        else:
            ratio = f"{r['median_ms'] / r['baseline_median_ms']:.1f}"
            ratio99 = f"{r['p99_ms'] / r['baseline_p99_ms']:.1f}"
            base = f"{r['baseline_median_ms']:.2f}"
        lines.append(f"| {r['label']} | {r['dtype']} | {r['K']} | {r['N']} | {r['median_ms']:.2f} | "
                     f"{r['p99_ms']:.2f} | {base} | {ratio} | {ratio99} |")
    return lines


def verdicts(rows: list[dict]) -> list[dict]:
    out = []
    for K, N in sorted({(r["K"], r["N"]) for r in rows}):
        peers = [r for r in rows if r["impl"] != "quadmppi" and (r["K"], r["N"]) == (K, N)]
        if not peers:
            continue
        best = min(peers, key=lambda r: r["median_ms"])
        ratio = best["median_ms"] / best["baseline_median_ms"]
        out.append({"K": K, "N": N, "fastest_peer": f"{best['impl']} {best['dtype']}",
                    "fastest_peer_median_ms": best["median_ms"], "quadmppi_median_ms": best["baseline_median_ms"],
                    "ratio": ratio, "target": TARGET, "met": bool(ratio >= TARGET)})
    return out


def write_whole(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def driver(args) -> int:
    t0 = time.time()
    load0 = os.getloadavg()
    parts, problems = [], {}
    for key, python, part in (
        ("pytorch-mppi", args.torch_python, ["--part", "torch"]),
        ("jax-mppi float32", args.jax_python, ["--part", "jax", "--dtype", "float32"]),
        ("jax-mppi float64", args.jax_python, ["--part", "jax", "--dtype", "float64"]),
    ):
        if key.startswith("jax") and args.no_jax:
            problems[key] = "skipped (--no-jax)"
            continue
        if key.startswith("jax") and args.jax_skip_reason:
            problems[key] = args.jax_skip_reason
            continue
        rep, why = run_part(python, part, args)
        if rep is None:
            problems[key] = why
        else:
            parts.append(rep)
    rows = []
    for rep in parts:
        for r in rep["rows"]:
            label = r["impl"] if r["impl"] != "quadmppi" else f"quadmppi (in the {rep['part']} process)"
            rows.append({**r, "label": label, "part": rep["part"]})
    result = {
        "what": "one control iteration (reference window + controller) on the paper's quadrotor problem; "
                "ratios against quadmppi's MPPIController.step timed in the same process on the same inputs",
        "machine": {"cpu": cpu_name(), "cores": os.cpu_count(), "loadavg_start": load0,
                    "loadavg_end": os.getloadavg()},
        "trajectory": "circle",
        "iters": args.iters, "warmup": args.warmup, "threads": args.threads,
        "parts": [{k: v for k, v in p.items() if k != "rows"} for p in parts],
        "install_or_run_problems": problems,
        "rows": rows,
        "target": verdicts(rows),
        "seconds": round(time.time() - t0, 1),
    }
    lines = table(rows)
    md = ["# quadmppi vs peer MPPI libraries (generated by bench.py)", "",
          f"Machine: {result['machine']['cpu']}, {result['machine']['cores']} cores (shared; load average "
          f"{load0[0]:.2f} at start, {result['machine']['loadavg_end'][0]:.2f} at end). "
          f"{args.iters} timed iterations after {args.warmup} warm-up, per row; torch with "
          f"{args.threads} threads; trajectory `circle`; quadmppi `MPPIConfig()` with K, N set (dt = 0.05 s).", ""]
    md += lines + [""]
    for v in result["target"]:
        md.append(f"- K = {v['K']}, N = {v['N']}: fastest peer {v['fastest_peer']} "
                  f"{v['fastest_peer_median_ms']:.2f} ms vs quadmppi {v['quadmppi_median_ms']:.2f} ms: "
                  f"{v['ratio']:.1f}× (target ≥ {TARGET:.0f}×: {'met' if v['met'] else 'NOT met'})")
    md.append("")
    md.append("Versions:")
    for p in parts:
        md.append(f"- {p['part']} process: " + ", ".join(f"{k} {v}" for k, v in p["versions"].items()))
    for p in parts:
        if "check" in p:
            c = p["check"]
            md.append(f"- agreement check ({p['part']}, float64, {c['cases']} random states/inputs, "
                      f"{c['cases_with_a_saturated_rotor']} with a clipped rotor, plus one whole-rollout cost): "
                      f"max relative difference {c['max_rel']:.1e} ({'< 1e-9: same problem' if c['ok_1e-9'] else 'FAILED'})")
    for k, why in problems.items():
        md.append(f"- {k}: not measured: {why}")
    write_whole(HERE / "results.json", json.dumps(result, indent=2) + "\n")
    write_whole(HERE / "results.md", "\n".join(md) + "\n")
    print("\n".join(md))
    return 0 if rows else 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--part", choices=("torch", "jax"))
    ap.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    ap.add_argument("--out")
    ap.add_argument("--iters", type=int, default=50)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2, help="torch intra-op threads")
    ap.add_argument("--sizes", nargs="+", default=[f"{K}x{N}" for K, N in SIZES], help="KxN ...")
    ap.add_argument("--torch-python", default=str(ROOT / ".venv-peers" / "bin" / "python"))
    ap.add_argument("--jax-python", default=str(ROOT / ".venv-peers-jax" / "bin" / "python"))
    ap.add_argument("--jax-skip-reason", default="", help="record this instead of running the jax parts")
    ap.add_argument("--no-jax", action="store_true")
    args = ap.parse_args(argv)
    args.sizes = [tuple(int(v) for v in s.lower().split("x")) for s in args.sizes]
    if args.part is None:
        return driver(args)
    sys.path.insert(0, str(HERE))
    rep = part_torch(args) if args.part == "torch" else part_jax(args)
    Path(args.out).write_text(json.dumps(rep))
    return 0


if __name__ == "__main__":
    sys.exit(main())
