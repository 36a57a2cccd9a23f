"""quadmppi against other MPPI libraries on the same quadrotor problem, in one run.

    python benchmarks/peers/bench.py [--iters 300] [--warmup 10]

The driver (this file without --part; standard library only) runs each part in its own
process, under the interpreter that has that peer installed, and merges what they report:

- part `torch` (`--torch-python`, default .venv-peers/bin/python): the agreement check of
  the torch model with quadmppi's (float64), then for each (K, N) pytorch-mppi eager and
  with torch.compile, float32 and float64;
- part `jax` (`--jax-python`, default .venv-peers-jax/bin/python: jax-mppi needs
  Python >= 3.12), once per dtype: for each (K, N) jax-mppi (jitted); the float64 process
  also runs the agreement check.

Each peer row is timed together with quadmppi's `MPPIController.step` in the same
process, on the same inputs, in alternating blocks (`common.time_paired`), and its
ratio is against that quadmppi timing. Writes results.json and results.md beside this file and prints the table.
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
TARGET = 25.0  # × the fastest peer's median (issue #15)
TARGET_P99 = 15.0  # × the p99 of the peer with the smallest p99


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
        variants = [(False, "float32"), (False, "float64")]
        if not args.no_torch_compile:
            variants += [(True, "float32"), (True, "float64")]
        for compiled, name in variants:
            dt = getattr(torch, name)

            def make(veh, cfg, dt=dt, compiled=compiled):
                prob = common.Problem.from_quadmppi(veh, cfg)
                return torch_peer.TorchPeer(prob, veh, cfg, dt, compile=compiled).step

            t0 = time.time()
            row = common.time_paired(make, K, N, args.iters, args.warmup)
            row.update(impl="pytorch-mppi", variant="torch.compile" if compiled else "eager", dtype=name,
                       wall_s_with_warmup=round(time.time() - t0, 1))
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
        def make(veh, cfg):
            return jax_peer.JaxPeer(common.Problem.from_quadmppi(veh, cfg), veh, cfg).step

        t0 = time.time()
        row = common.time_paired(make, K, N, args.iters, args.warmup)
        row.update(impl="jax-mppi", variant="jit", dtype=args.dtype, wall_s_with_warmup=round(time.time() - t0, 1))
        rows.append(row)
        _progress(row)
    out["rows"] = rows
    return out


def _numba_threads():
    import numba

    return {"threads": numba.get_num_threads(), "layer": numba.config.THREADING_LAYER}


def _progress(row):
    print(f"  {row['impl'] + (' compiled' if row.get('variant') == 'torch.compile' else ''):<22} {row['dtype']:<8} K={row['K']:<5} N={row['N']:<3} "
          f"median {row['median_ms']:8.2f} ms  (quadmppi {row['baseline_median_ms']:.2f} ms)",
          file=sys.stderr, flush=True)


# -- driver --------------------------------------------------------------------------------
def run_part(python: str, part: list[str], args) -> tuple[dict | None, str | None]:
    """Run one part in `python`; (its report, None) or (None, why it failed)."""
    if not Path(python).exists():
        return None, f"{python} not found (the venv was not created: see run.sh's output)"
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "part.json"
        extra = ["--no-torch-compile"] if args.no_torch_compile else []
        cmd = [python, str(Path(__file__)), *part, *extra, "--out", str(out), "--iters", str(args.iters),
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
    head = ("| peer | dtype | K | N | median ms | p99 ms | quadmppi median ms | quadmppi p99 ms "
            "| ratio peer/quadmppi (median) | ratio (p99) |")
    lines = [head, "|" + "---|" * 10]
    for r in sorted(rows, key=lambda r: (r["K"], r["N"])):
        lines.append(
            f"| {r['label']} | {r['dtype']} | {r['K']} | {r['N']} | {r['median_ms']:.2f} | {r['p99_ms']:.2f} | "
            f"{r['baseline_median_ms']:.2f} | {r['baseline_p99_ms']:.2f} | "
            f"{r['median_ms'] / r['baseline_median_ms']:.1f} | {r['p99_ms'] / r['baseline_p99_ms']:.1f} |")
    return lines


def verdicts(rows: list[dict]) -> list[dict]:
    out = []
    for K, N in sorted({(r["K"], r["N"]) for r in rows}):
        peers = [r for r in rows if (r["K"], r["N"]) == (K, N)]
        if not peers:
            continue
        best = min(peers, key=lambda r: r["median_ms"])
        ratio = best["median_ms"] / best["baseline_median_ms"]
        tight = min(peers, key=lambda r: r["p99_ms"])  # the peer with the smallest p99
        ratio99 = tight["p99_ms"] / tight["baseline_p99_ms"]
        out.append({"K": K, "N": N, "fastest_peer": f"{best['label']} {best['dtype']}",
                    "fastest_peer_median_ms": best["median_ms"], "quadmppi_median_ms": best["baseline_median_ms"],
                    "ratio": ratio, "target": TARGET, "met": bool(ratio >= TARGET),
                    "tightest_peer": f"{tight['label']} {tight['dtype']}", "tightest_peer_p99_ms": tight["p99_ms"],
                    "quadmppi_p99_ms": tight["baseline_p99_ms"], "ratio_p99": ratio99, "target_p99": TARGET_P99,
                    "met_p99": bool(ratio99 >= TARGET_P99)})
    return out


def lead_ms() -> float:
    """The untimed lead-in of every block [ms] (`common.LEAD_S`)."""
    from common import LEAD_S

    return LEAD_S * 1e3


def lead_in(ms: float | None) -> str:
    """How every block starts, in results.md (results.json from before the lead-in: one iteration)."""
    if ms is None:
        return "each after one untimed iteration (so both see the same load)"
    return (f"each after untimed iterations, at least one and for at least {ms:.0f} ms (so both see the same "
            f"load, and no timing includes the other library's threads still spinning)")


def qm_precision() -> str:
    """The rollout kernel precision of `MPPIConfig()` (what the quadmppi rows ran)."""
    try:
        import quadmppi as qm

        return qm.MPPIConfig().precision
    except Exception:  # the table is still written
        return "default"


def write_whole(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def git_state() -> dict:
    """The checkout quadmppi was timed from: HEAD and the files changed on top of it, of quadmppi's
    source and of this benchmark (its results excepted)."""
    def git(*a):
        p = subprocess.run(["git", *a], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        return p.stdout if p.returncode == 0 else None

    head, status = git("rev-parse", "HEAD"), git("status", "--porcelain", "--", "src", "benchmarks/peers")
    changed = [line[3:] for line in status.splitlines() if line.strip()] if status else []
    return {"head": head.strip() if head else None,
            "src_changes": [f for f in changed if not f.startswith("benchmarks/peers/results.")]}


def render(result: dict) -> str:
    """results.md from the result dict (also: `bench.py --render` from results.json)."""
    load0, load1 = result["machine"]["loadavg_start"], result["machine"]["loadavg_end"]
    g = result.get("git") or {}
    src = (f"quadmppi from commit {g['head'][:10]}"
           + (f" plus uncommitted changes to {', '.join(g['src_changes'])}" if g.get("src_changes") else "")
           + (f" ({g['note']})" if g.get("note") else "") + ". ") if g.get("head") else ""
    md = ["# quadmppi vs peer MPPI libraries (generated by bench.py)", "",
          f"Machine: {result['machine']['cpu']}, {result['machine']['cores']} cores (shared; load average "
          f"{load0[0]:.2f} at start, {load1[0]:.2f} at end). {src}"
          f"Each row: a peer and quadmppi's `MPPIController.step` in one process, {result['warmup']} warm-up "
          f"iterations each, then the same {result['iters']} (t, state) pairs in alternating blocks of 10, "
          f"{lead_in(result.get('lead_ms'))}; an iteration includes sampling "
          f"the reference window. torch with {result['threads']} threads; trajectory `circle`; quadmppi "
          f"`MPPIConfig()` with K, N set (dt = 0.05 s), its {qm_precision()} rollout kernel (float64 host).", ""]
    md += table(result["rows"]) + [""]
    for v in result["target"]:
        md.append(f"- K = {v['K']}, N = {v['N']}: fastest peer {v['fastest_peer']} "
                  f"{v['fastest_peer_median_ms']:.2f} ms vs quadmppi {v['quadmppi_median_ms']:.2f} ms: "
                  f"{v['ratio']:.1f}× (target ≥ {TARGET:.0f}×: {'met' if v['met'] else 'NOT met'}); at p99 "
                  f"{v['tightest_peer']} {v['tightest_peer_p99_ms']:.2f} ms vs quadmppi {v['quadmppi_p99_ms']:.2f} ms: "
                  f"{v['ratio_p99']:.1f}× (target ≥ {TARGET_P99:.0f}×: {'met' if v['met_p99'] else 'NOT met'})")
    md.append("")
    md.append("Versions:")
    for p in result["parts"]:
        md.append(f"- {p['part']} process: " + ", ".join(f"{k} {v}" for k, v in p["versions"].items()))
    for p in result["parts"]:
        if "check" in p:
            c = p["check"]
            md.append(f"- agreement check ({p['part']}, float64, {c['cases']} random states/inputs, "
                      f"{c['cases_with_a_saturated_rotor']} with a clipped rotor, plus one whole-rollout cost): "
                      f"max relative difference {c['max_rel']:.1e} "
                      f"({'< 1e-9: same problem' if c['ok_1e-9'] else 'FAILED'})")
    for k, why in result["install_or_run_problems"].items():
        md.append(f"- {k}: not measured: {why}")
    return "\n".join(md) + "\n"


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
            if r.get("variant") == "torch.compile":
                label = f"{r['impl']} + torch.compile"
            else:
                label = r["impl"]
            rows.append({**r, "label": label, "part": rep["part"]})
    result = {
        "what": "one control iteration (reference window + controller) on the paper's quadrotor problem; "
                "each peer row is timed together with quadmppi's MPPIController.step (baseline_*) in one "
                "process, on the same inputs, in alternating blocks of iterations",
        "machine": {"cpu": cpu_name(), "cores": os.cpu_count(), "loadavg_start": load0,
                    "loadavg_end": os.getloadavg()},
        "trajectory": "circle",
        "iters": args.iters, "warmup": args.warmup, "threads": args.threads, "lead_ms": lead_ms(),
        "parts": [{k: v for k, v in p.items() if k != "rows"} for p in parts],
        "install_or_run_problems": problems,
        "rows": rows,
        "target": verdicts(rows),
        "seconds": round(time.time() - t0, 1),
        "git": git_state(),
    }
    write_whole(HERE / "results.json", json.dumps(result, indent=2) + "\n")
    md = render(result)
    write_whole(HERE / "results.md", md)
    print(md, end="")
    return 0 if rows else 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--part", choices=("torch", "jax"))
    ap.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    ap.add_argument("--out")
    # 300: a p99 of 50 iterations is their largest but one (one spike decides it); of 300, the fourth
    ap.add_argument("--iters", type=int, default=300)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2, help="torch intra-op threads")
    ap.add_argument("--sizes", nargs="+", default=[f"{K}x{N}" for K, N in SIZES], help="KxN ...")
    ap.add_argument("--torch-python", default=str(ROOT / ".venv-peers" / "bin" / "python"))
    ap.add_argument("--jax-python", default=str(ROOT / ".venv-peers-jax" / "bin" / "python"))
    ap.add_argument("--jax-skip-reason", default="", help="record this instead of running the jax parts")
    ap.add_argument("--no-jax", action="store_true")
    ap.add_argument("--no-torch-compile", action="store_true", help="skip the torch.compile rows")
    ap.add_argument("--render", action="store_true", help="rewrite results.md from results.json; run nothing")
    args = ap.parse_args(argv)
    args.sizes = [tuple(int(v) for v in s.lower().split("x")) for s in args.sizes]
    if args.render:
        md = render(json.loads((HERE / "results.json").read_text()))
        write_whole(HERE / "results.md", md)
        print(md, end="")
        return 0
    if args.part is None:
        return driver(args)
    sys.path.insert(0, str(HERE))
    rep = part_torch(args) if args.part == "torch" else part_jax(args)
    Path(args.out).write_text(json.dumps(rep))
    return 0


if __name__ == "__main__":
    sys.exit(main())
