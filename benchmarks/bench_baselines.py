"""CPU per step of the baselines' closed loops, the plant's fast path against its generic one, side by side (not a test).

    PYTHONPATH=. python benchmarks/bench_baselines.py                       # highway1 and udds
    PYTHONPATH=. python benchmarks/bench_baselines.py configs/udds.yaml --repeat 3

For every baseline of each scenario (fixed-gap, time-gap, IDM, ...: every controller that is not an
Eco-CACC or an optimum), the closed loop (:func:`ecocacc.closedloop.simulate`) runs in turn

- ``generic``: the plant as it was before the fast path: RK4 through :func:`ecocacc.vehicle.rk4_step`
  with closures, tuples and one call per physical term, the torque limits computed on every
  plant step (no one-entry cache), and the baselines' root search asking for the whole plant step (with the search for
  the stopping instant) where it needs only the end speed;
- ``fast``: the plant as it is (:mod:`ecocacc.plant`: straight-line RK4 recorded from
  :mod:`ecocacc.vehicle`, the envelope once per speed, :meth:`~ecocacc.plant.Plant.end_speed`),

alternately, ``--repeat`` times, and prints the thread-CPU per step (median over repeats) of each,
their ratio, and whether the two trajectories are identical bit for bit (they must be: the fast
path does the same floating-point operations). The closed loop's own bookkeeping is the same in
both (it is measured as it is). The load average is printed before and after.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from ecocacc import plant as plant_mod  # noqa: E402
from ecocacc.closedloop import simulate  # noqa: E402
from ecocacc.forecast import make_forecast, unimpaired  # noqa: E402
from ecocacc.registry import run_envelope  # noqa: E402
from ecocacc.runner import build_controller  # noqa: E402
from ecocacc.scenario import load_scenario  # noqa: E402


class GenericPlant(plant_mod.Plant):
    """The plant without its fast path (module docstring)."""

    def __init__(self, p, ts_s, envelope=None):
        super().__init__(p, ts_s, envelope)
        self._rk4_flat = None

    def torque_limits_Nm(self, speed_mps):
        plant_mod._LIMIT_AT[0] = None   # computed on every call
        return super().torque_limits_Nm(speed_mps)

    def end_speed(self, pos_m, speed_mps, torque_Nm, brake_N, target):
        return self.step(pos_m, speed_mps, torque_Nm, brake_N, target).speed_mps


def run(sc, name: str, generic: bool):
    ctrl = build_controller(sc, name)
    if generic:  # the controller's own plant model and the loop's plant (closedloop imports Plant from ecocacc.plant)
        ctrl.plant = GenericPlant(ctrl.plant.p, ctrl.plant.ts, ctrl.plant.envelope)
    import ecocacc.closedloop as cl

    saved = cl.Plant
    cl.Plant = GenericPlant if generic else saved
    try:
        fc = make_forecast(unimpaired(sc.spec.forecast), sc.trace)
        c0 = time.thread_time()
        traj = simulate(ctrl, sc.trace, sc.preset, fc, sc.spec.target.initial_gap_m, sc.spec.ego.initial_speed_mps,
                        envelope=run_envelope(sc.preset, sc))
        return (time.thread_time() - c0) / traj.steps, traj
    finally:
        cl.Plant = saved


def same(a, b) -> bool:
    for k, x in a.columns.items():
        if k == "solve_time_s":
            continue
        y = b.columns[k]
        if not (np.array_equal(x, y, equal_nan=True) if np.asarray(x).dtype.kind == "f" else np.array_equal(x, y)):
            return False
    return True


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("configs", nargs="*", default=["configs/highway1.yaml", "configs/udds.yaml"])
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    la = os.getloadavg()
    print(f"load average {la[0]:.2f} {la[1]:.2f} (cores {os.cpu_count()}); python {sys.version.split()[0]}")
    print(f"{'scenario':10s} {'controller':10s} {'steps':>6s} {'generic ms/step':>16s} {'fast ms/step':>13s} "
          f"{'fast/generic':>13s}  identical")
    for cfg in args.configs:
        sc = load_scenario(cfg)
        names = [n for n, s in sc.controllers.items() if s.type not in ("eco-cacc", "offline-optimal")]
        for name in names:
            t = {True: [], False: []}
            ok = True
            for _ in range(args.repeat):
                tf, fast = run(sc, name, False)
                tg, gen = run(sc, name, True)
                t[False].append(tf)
                t[True].append(tg)
                ok = ok and same(fast, gen)
            g, f = statistics.median(t[True]) * 1e3, statistics.median(t[False]) * 1e3
            print(f"{sc.name:10s} {name:10s} {fast.steps:6d} {g:16.4f} {f:13.4f} {f / g:13.3f}  {ok}", flush=True)
    la = os.getloadavg()
    print(f"load average {la[0]:.2f} {la[1]:.2f}")


if __name__ == "__main__":
    main()
