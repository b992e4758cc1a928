"""SUMO's own car-following models driving the ego, in lock-step with the closed loop (libsumo).

Optional extra ``ecocacc[sumo]`` (the eclipse-sumo and libsumo wheels). At
every step k the controller

1. puts SUMO's two vehicles into the closed loop's state at t_k: the target
   at its trace position and speed, the ego at the plant's position, speed
   and last-step acceleration (``vehicle.moveTo`` and
   ``vehicle.setPreviousSpeed``, only where SUMO's state differs by more than
   1 µm or 1 nm/s, which after a step without saturation it does not);
2. tells the target its speed at t_k+1 (``setSpeed`` with ``speedMode`` 32:
   every check off, so it drives the trace exactly) and advances SUMO one
   step (``simulationStep``): SUMO's model decides the ego's speed at t_k+1
   from the state at t_k, as it does for any vehicle;
3. reaches that speed through the vehicle's torque and brake envelope
   exactly as the fixed-gap ACC does
   (:func:`ecocacc.acc.fixed_gap.command_for_speed`); the plant, the recording
   and the evaluator are those of every controller.

SUMO settings: step length = the scenario's ``ts_s`` (action step length the
same, so the ego decides at every step); ``--step-method.ballistic`` per
``step_method`` (default ballistic); both vehicles inserted at t = 0 with
``insertionChecks="none"`` at their exact positions and speeds (SUMO would
otherwise refuse or delay an insertion it deems unsafe); the ego keeps
SUMO's default ``speedMode`` 31 (all of its model's safety checks);
the vType checked against SUMO's schema first (``sumo
--xml-validation.routes always``: libsumo itself would ignore a misspelt
attribute); ``--collision.action none`` (a collision is ecocacc's to report);
``--time-to-teleport -1`` (a long stop is not a jam). Network: one straight
single-lane edge (netconvert from the eclipse-sumo wheel), speed limit
100 m/s, long enough for the whole trace plus 2 km, so that neither the
speed limit nor the lane's end ever acts (the ego's desired speed is its
vType ``maxSpeed``). Gap: the target's front is placed its length ahead of
``target_pos_m``, so SUMO's leader gap (back of the target to the ego's front,
minus the ego's minGap) is ecocacc's ``gap_m`` − minGap, as SUMO's models
expect.
"""

from __future__ import annotations

import atexit
import contextlib
import io
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from xml.sax.saxutils import quoteattr

from ..control import Command, Observation
from ..errors import InputError
from ..params import VehicleParams
from ..plant import Plant, PlantEnvelope
from .fixed_gap import REST_BELOW_MPS, command_for_speed
from .sumo_spec import VTYPE_DEFAULTS, SumoSpec

EGO, TARGET, LANE = "ego", "target", "e_0"
ORIGIN_M = 10.0
"""Position of the ego's front on the lane at t = 0."""
TARGET_LENGTH_M = 5.0
LANE_SPEED_MPS = 100.0
POS_TOL_M, SPEED_TOL_MPS = 1e-6, 1e-9

_active: "SumoFollower | None" = None


def import_libsumo(file: str | None = None, key: str | None = None):
    """libsumo, or a one-line InputError saying how to install the extra."""
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # libsumo prints a pyarrow version note on import
            import libsumo
        import sumo
    except ImportError:
        raise InputError(file, key, "sumo", "a controller type whose software is installed: "
                         "pip install 'ecocacc[sumo]' (eclipse-sumo and libsumo) for type sumo") from None
    return libsumo, Path(sumo.SUMO_HOME)


def _close_active() -> None:
    global _active
    if _active is not None:
        _active.close()


atexit.register(_close_active)


class SumoFollower:
    horizon_steps = 1

    def __init__(self, name: str, spec: SumoSpec, vehicle: VehicleParams, trace, scenario,
                 envelope: PlantEnvelope | None = None):
        self.name = name
        self.spec = spec
        self.ts = float(scenario.ts_s)
        self.plant = Plant(vehicle, self.ts, envelope)
        self.steps = int(trace.steps)
        self.file = str(getattr(scenario, "path", "")) or None
        self.key = f"controllers.{name}"
        self.libsumo, home = import_libsumo(self.file, f"{self.key}.type")
        self.dir = Path(tempfile.mkdtemp(prefix="ecocacc-sumo-"))
        gap0 = float(scenario.spec.target.initial_gap_m)
        length = float(trace.pos_m[-1] - trace.pos_m[0]) + gap0 + TARGET_LENGTH_M + ORIGIN_M + 2000.0
        self._write_network(home, length)
        self._write_routes(gap0, float(trace.speed_mps[0]))
        self.running = False
        self.prev_speed: float | None = None
        self._validate(home)

    # -- files ---------------------------------------------------------
    def _write_network(self, home: Path, length_m: float) -> None:
        (self.dir / "n.nod.xml").write_text(
            f'<nodes><node id="a" x="0" y="0"/><node id="b" x="{length_m:.3f}" y="0"/></nodes>\n')
        (self.dir / "e.edg.xml").write_text(
            f'<edges><edge id="e" from="a" to="b" numLanes="1" speed="{LANE_SPEED_MPS}"/></edges>\n')
        exe = home / "bin" / "netconvert"
        res = subprocess.run([str(exe), "-n", "n.nod.xml", "-e", "e.edg.xml", "-o", "net.net.xml",
                              "--no-turnarounds", "true", "--no-warnings", "true"],
                             cwd=self.dir, capture_output=True, text=True)
        if res.returncode != 0:
            raise RuntimeError(f"netconvert failed: {res.stderr.strip().splitlines()[-1:]}")

    def _vtype_attrs(self) -> dict[str, float | int | str]:
        return {**VTYPE_DEFAULTS, **self.spec.params}

    def _write_routes(self, gap0: float, v0: float) -> None:
        attrs = " ".join(f"{k}={quoteattr(str(v))}" for k, v in self._vtype_attrs().items())
        model = self.spec.model
        target_pos = ORIGIN_M + gap0 + TARGET_LENGTH_M
        (self.dir / "r.rou.xml").write_text(f"""<routes>
  <vType id="target_t" carFollowModel="{model}" length="{TARGET_LENGTH_M}" minGap="0" maxSpeed="{LANE_SPEED_MPS}"
         speedFactor="1" speedDev="0" accel="50" decel="50" emergencyDecel="50"/>
  <vType id="ego_t" carFollowModel="{model}" {attrs}/>
  <route id="r" edges="e"/>
  <vehicle id="{TARGET}" type="target_t" route="r" depart="0" departPos="{target_pos:.6f}" departSpeed="{v0:.9f}" insertionChecks="none"/>
  <vehicle id="{EGO}" type="ego_t" route="r" depart="0" departPos="{ORIGIN_M}" departSpeed="{v0:.9f}" insertionChecks="none"/>
</routes>
""")

    def _validate(self, home: Path) -> None:
        """SUMO's verdict on the vType attributes, before any run.

        libsumo does not check its input against SUMO's XML schemas (a misspelt
        attribute would be ignored), so the ``sumo`` binary loads the files once
        with ``--xml-validation.routes always`` and stops at t = 0.
        """
        env = {**os.environ, "SUMO_HOME": str(home)}
        res = subprocess.run([str(home / "bin" / "sumo"), "-n", "net.net.xml", "-r", "r.rou.xml", "--end", "0",
                              "--xml-validation.routes", "always", "--no-step-log", "true", "--no-warnings", "true"],
                             cwd=self.dir, capture_output=True, text=True, env=env)
        if res.returncode != 0:
            lines = [ln.strip() for ln in (res.stderr + res.stdout).splitlines() if ln.strip().startswith("Error:")]
            msg = lines[0].removeprefix("Error:").strip() if lines else f"exit status {res.returncode}"
            raise InputError(self.file, f"{self.key}.params", dict(self.spec.params),
                             f"vType attributes SUMO accepts for carFollowModel {self.spec.model} (SUMO: {msg})")

    # -- SUMO process ------------------------------------------------------
    def _start(self) -> None:
        global _active
        if _active is not None:
            _active.close()
        ls = self.libsumo
        args = ["sumo", "-n", str(self.dir / "net.net.xml"), "-r", str(self.dir / "r.rou.xml"),
                "--step-length", repr(self.ts),
                "--step-method.ballistic", "true" if self.spec.step_method == "ballistic" else "false",
                "--collision.action", "none", "--time-to-teleport", "-1",
                "--no-step-log", "true", "--no-warnings", "true", "--duration-log.disable", "true",
                "--error-log", str(self.dir / "error.log"), "--seed", "0"]
        try:
            ls.start(args)
            ls.simulationStep()  # inserts both vehicles
            if set(ls.vehicle.getIDList()) != {EGO, TARGET}:
                raise RuntimeError("SUMO did not insert both vehicles")
        except Exception as exc:  # libsumo raises its own exception types
            with contextlib.suppress(Exception):
                ls.close()
            log = (self.dir / "error.log")
            text = log.read_text().strip() if log.exists() else ""
            lines = text.splitlines() if text else str(exc).strip().splitlines()
            msg = lines[-1].removeprefix("Error:").strip() if lines else type(exc).__name__
            raise InputError(self.file, f"{self.key}.params", dict(self.spec.params),
                             f"vType attributes SUMO accepts for carFollowModel {self.spec.model} (SUMO: {msg})") from None
        ls.vehicle.setSpeedMode(TARGET, 32)
        self.running = True
        _active = self

    def close(self) -> None:
        global _active
        if self.running:
            with contextlib.suppress(Exception):
                self.libsumo.close()
            self.running = False
        if _active is self:
            _active = None

    def __del__(self):
        with contextlib.suppress(Exception):
            shutil.rmtree(self.dir, ignore_errors=True)

    def reset(self) -> None:
        self.close()
        self._start()
        self.prev_speed = None

    # -- lock-step -------------------------------------------------------------
    def _sync(self, veh: str, front_m: float, speed: float, accel: float | None) -> None:
        v = self.libsumo.vehicle
        if abs(v.getLanePosition(veh) - front_m) > POS_TOL_M:
            v.moveTo(veh, LANE, front_m)
        if abs(v.getSpeed(veh) - speed) > SPEED_TOL_MPS:
            if accel is None:
                v.setPreviousSpeed(veh, speed)
            else:
                v.setPreviousSpeed(veh, speed, accel)

    def step(self, t: float, obs: Observation) -> Command:
        t0 = time.perf_counter()
        if not self.running:
            self._start()
        ls = self.libsumo
        a_ego = None if self.prev_speed is None else (obs.ego_speed_mps - self.prev_speed) / self.ts
        self.prev_speed = obs.ego_speed_mps
        self._sync(TARGET, ORIGIN_M + obs.target_pos_m + TARGET_LENGTH_M, obs.target_speed_mps, None)
        self._sync(EGO, ORIGIN_M + obs.ego_pos_m, obs.ego_speed_mps, a_ego)
        v_next_target = float(obs.forecast.speed_mps[1])
        ls.vehicle.setSpeed(TARGET, v_next_target)
        ls.simulationStep()
        if EGO not in ls.vehicle.getIDList():
            raise RuntimeError("SUMO removed the ego vehicle (end of the lane reached)")
        v_des = float(ls.vehicle.getSpeed(EGO))
        if obs.k >= self.steps - 1:
            self.close()
        torque, brake, status = command_for_speed(self.plant, obs, v_next_target, v_des, REST_BELOW_MPS)
        return Command(torque, brake, status=status, solve_time_s=time.perf_counter() - t0,
                       extra={"sumo_speed_mps": v_des})
