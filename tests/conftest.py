"""Under pytest-xdist (`make test`), worker i starts by loading the rollout kernel in both
precisions, beginning with precision i mod 2. On a fresh clone the two workers thus compile the
two precisions side by side, each holding quadmppi's compile lock (`_numba_cache.compile_once`),
and each then loads the other's from the disk cache instead of compiling the same one again
(docs/decisions.md, "Test run"). With a warm cache this is a load of a few seconds; without
xdist nothing is done here."""
from __future__ import annotations

import os

import pytest


@pytest.fixture(scope="session", autouse=True)
def _kernels_compiled_once_between_the_workers():
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    if not worker.startswith("gw"):
        return
    import quadmppi as qm

    order = ("float32", "float64") if int(worker[2:] or 0) % 2 == 0 else ("float64", "float32")
    for precision in order:
        qm.MPPIController(qm.VehicleParams.paper_sim(), qm.MPPIConfig(K=64, precision=precision))
