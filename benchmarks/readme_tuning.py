"""The README's tuning table, regenerated from its spec: `configs/tuning.toml`.

    python benchmarks/readme_tuning.py [--workers N] [--ray [ADDRESS]] [--out out/sweep/tuning] [--check]

Runs `quadmppi sweep configs/tuning.toml` (each configuration changes one thing from the one
above it, from Table II to `MPPIConfig()`), then replaces the table between the README's
markers `<!-- sweep: configs/tuning.toml -->` and `<!-- /sweep -->` with the mean position
error per configuration and trajectory, the best of each column in bold. `--check` writes
nothing and exits 1 when the README's table differs from the one the sweep gives.
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SPEC = "configs/tuning.toml"
MARKERS = re.compile(r"(<!-- sweep: configs/tuning.toml -->\n)(.*?)(\n<!-- /sweep -->)", re.S)


def table(rows) -> str:
    """The mean error table of the rows, each column's least in bold."""
    from quadmppi.experiments import sweep as sw

    lines = sw.markdown_table(rows, "trajectory").splitlines()
    cells = [ln.strip("|").split("|") for ln in lines[2:]]
    for j in range(1, len(cells[0])):
        best = min(float(c[j]) for c in cells)
        for c in cells:
            if float(c[j]) == best:
                c[j] = f" **{c[j].strip()}** "
    return "\n".join(lines[:2] + ["|" + "|".join(c) + "|" for c in cells])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", default=None)
    ap.add_argument("--ray", nargs="?", const="", default=None)
    ap.add_argument("--out", default="out/sweep/tuning")
    ap.add_argument("--check", action="store_true")
    args = ap.parse_args()
    from quadmppi.cli import main as quadmppi
    from quadmppi.experiments import sweep as sw

    argv = ["sweep", str(REPO / SPEC), "--out", args.out, "--no-progress"]
    argv += ["--workers", args.workers] if args.workers else []
    argv += ["--ray", *([args.ray] if args.ray else [])] if args.ray is not None else []
    status = quadmppi(argv)
    if status not in (0, 1):
        return status
    new = table(sw.read_rows(Path(args.out) / "runs.csv"))
    readme = REPO / "README.md"
    text = readme.read_text()
    m = MARKERS.search(text)
    if m is None:
        sys.exit(f"{readme}: no markers <!-- sweep: {SPEC} --> … <!-- /sweep -->")
    print(new)
    if args.check:
        same = m.group(2).strip() == new.strip()
        print("README table: " + ("up to date" if same else "differs from the sweep"))
        return 0 if same else 1
    from quadmppi.io import write_text

    write_text(readme, text[:m.start(2)] + new + text[m.end(2):])
    print(f"wrote the table into {readme}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
