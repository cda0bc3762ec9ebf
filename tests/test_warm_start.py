"""No control step compiles: once a world is built (its warm-ups done), flying it adds no
numba specialisation to any of the package's kernels.

A kernel compiled for other argument types than a flight passes (a C-contiguous array where
the flight passes a view of MuJoCo's ``qpos``, a writable array where a wind field hands out a
read-only one) compiles again, or loads from numba's cache, inside a control step. The check
runs in a fresh interpreter, where only what the build loaded is loaded, over flights that take
the fast guidance step, the general one (failure, reconfiguration, avoidance, a lossy radio
with latency), a cell-grid team (N > 24) and a wind field.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

_SCRIPT = textwrap.dedent("""
    import dataclasses, json, sys
    import numba
    from mjquad import sim
    from mjquad.io import scenario

    def specialisations():
        out = {}
        for name, mod in list(sys.modules.items()):
            if not name.startswith("mjquad"):
                continue
            for attr, f in vars(mod).items():
                if isinstance(f, numba.core.registry.CPUDispatcher):
                    out[f"{name}.{attr}"] = {str(s) for s in f.signatures}
        return out

    def cases():
        for name in ("failure", "reconfigure", "obstacle", "wind"):
            yield name, scenario.load(name)
        free = scenario.load("free")
        yield "free N=30", dataclasses.replace(
            free, duration_s=8.0, team=dataclasses.replace(free.team, size=30))
        yield "free lossy", dataclasses.replace(
            free, duration_s=8.0, comms=dataclasses.replace(free.comms, loss=0.2,
                                                             latency_s=0.03))

    # The metrics' separation kernel loads when a run's metrics are first measured (after the
    # flight on this path): load it first, so that only the flights' own compiles count.
    from mjquad.io import accumulate
    accumulate.warm_up()
    report = {}
    for name, sc in cases():
        built = sim.build(sc)
        before = specialisations()
        result = sim.execute(built)
        after = specialisations()
        new = {k: sorted(v - before.get(k, set())) for k, v in after.items()}
        report[name] = {"status": result.status,
                        "compiled": {k: v for k, v in new.items() if v}}
    print(json.dumps(report))
""")


def test_no_flight_compiles_a_kernel_after_the_build():
    run = subprocess.run([sys.executable, "-c", _SCRIPT], capture_output=True, text=True,
                         timeout=600, env={**os.environ, "MUJOCO_GL": "disable"})
    assert run.returncode == 0, run.stderr[-2000:]
    report = json.loads(run.stdout.strip().splitlines()[-1])
    assert len(report) == 6
    for name, case in report.items():
        assert case["status"] == "completed", (name, case)  # the whole flight was flown
        assert case["compiled"] == {}, (name, case["compiled"])

