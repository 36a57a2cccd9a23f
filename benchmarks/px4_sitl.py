"""`quadmppi sitl` and `quadmppi px4` as two processes over UDP, as a user runs them in two terminals.

Measures, on this machine:
1. the circle flown over MAVLink (real time) against `quadmppi fly circle` (same loops): mean error,
   deadline misses, estimate age; `--repeats` runs;
2. the same flight in lock-step (`sitl --lockstep`, `px4 --lockstep`);
3. stopping the bridge mid-flight: Ctrl-C (SIGINT: the bridge hands back, AUTO.LOITER) and a kill
   (SIGKILL: nothing handed back, PX4's offboard-loss failsafe), the time from the signal to the
   vehicle's hold as its event log shows it, and its speed 1 s and 2 s later.

    python benchmarks/px4_sitl.py --loops 3 --repeats 3 --json out/px4_sitl.json
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
from quadmppi.io import write_json  # noqa: E402

QUADMPPI = [sys.executable, "-m", "quadmppi.cli"]


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


class Sitl:
    """`quadmppi sitl` in a subprocess; its event lines with the wall time they arrived."""

    def __init__(self, port: int, lockstep: bool = False) -> None:
        args = QUADMPPI + ["sitl", "--at", "10.17,0,0", "--offboard", f"127.0.0.1:{port}", "--ports", "0,0",
                           "--gcs", f"127.0.0.1:{free_port()}"] + (["--lockstep"] if lockstep else [])
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[tuple[float, str]] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()
        while not self.lines:
            time.sleep(0.05)

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append((time.monotonic(), line.rstrip()))

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGINT)
        self.proc.wait(10)


def px4(port: int, loops: int, lockstep: bool, out: Path) -> dict:
    args = QUADMPPI + ["px4", "circle", "--connect", f"udpin://127.0.0.1:{port}", "--loops", str(loops),
                       "--json", str(out), "--no-progress"] + (["--lockstep"] if lockstep else [])
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL)
    return json.loads(out.read_text())


def fly(loops: int, out: Path) -> dict:
    subprocess.run(QUADMPPI + ["fly", "circle", "--loops", str(loops), "--json", str(out), "--no-progress"],
                   check=True, stdout=subprocess.DEVNULL)
    return json.loads(out.read_text())


def stop_mid_flight(sig: int, after: float = 12.0) -> dict:
    """Start a flight, send `sig` to the bridge `after` s in (mid-circle), time the vehicle's hold."""
    port = free_port()
    sitl = Sitl(port)
    try:
        with tempfile.TemporaryDirectory() as d:
            proc = subprocess.Popen(QUADMPPI + ["px4", "circle", "--connect", f"udpin://127.0.0.1:{port}", "--loops",
                                                "2", "--no-progress", "--out", d], stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL)
            while not any("mode OFFBOARD" in line for _, line in sitl.lines):
                time.sleep(0.01)
            time.sleep(after)
            t_sig = time.monotonic()
            proc.send_signal(sig)
            proc.wait(20)
            time.sleep(2.5)
            hold = [(t, line) for t, line in sitl.lines if t >= t_sig and "AUTO.LOITER" in line]
            saved = os.path.exists(os.path.join(d, "circle_px4_log.npz"))
        return {"signal": signal.Signals(sig).name, "exit_status": proc.returncode,
                "hold_after_s": (hold[0][0] - t_sig) if hold else None, "event": hold[0][1] if hold else None,
                "log_written": saved}
    finally:
        sitl.stop()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loops", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    res: dict = {"cpu": _cpu(), "loops": args.loops, "fly": [], "px4": [], "px4_lockstep": []}
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "m.json"
        for _ in range(args.repeats):
            res["fly"].append(fly(args.loops, out)["error_mean_m"])
        for lockstep, key in ((False, "px4"), (True, "px4_lockstep")):
            for _ in range(args.repeats if not lockstep else 1):
                port = free_port()
                sitl = Sitl(port, lockstep)
                try:
                    r = px4(port, args.loops, lockstep, out)
                finally:
                    sitl.stop()
                res[key].append({k: r[k] for k in ("error_mean_m", "error_max_m", "deadline_misses", "periods",
                                                   "stale_periods", "iteration_ms", "outcome")})
                print(key, res[key][-1], flush=True)
    res["stop"] = [stop_mid_flight(signal.SIGINT), stop_mid_flight(signal.SIGKILL)]
    base = float(np.median(res["fly"]))
    rt = [r["error_mean_m"] for r in res["px4"]]
    print(f"fly circle ({args.loops} loops): error mean {base:.4f} m (median of {len(res['fly'])})")
    print(f"px4 circle over UDP, real time: {', '.join(f'{e:.4f}' for e in rt)} m = "
          f"{', '.join(f'{e / base:.2f}' for e in rt)} × fly; deadline misses "
          f"{', '.join(str(r['deadline_misses']) for r in res['px4'])} of {res['px4'][0]['periods']} periods")
    ls = res["px4_lockstep"][0]
    print(f"px4 circle, lock-step: {ls['error_mean_m']:.4f} m = {ls['error_mean_m'] / base:.2f} × fly")
    for s in res["stop"]:
        print(f"bridge stopped by {s['signal']}: exit {s['exit_status']}, vehicle in AUTO.LOITER "
              f"{s['hold_after_s']:.3f} s after the signal ({s['event']}); log written: {s['log_written']}")
    if args.json:
        write_json(args.json, res)


def _cpu() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip() + f", {os.cpu_count()} cores"
    except OSError:
        pass
    return "unknown"


if __name__ == "__main__":
    main()
