"""Write traces/sudden_brake_6mps2.csv: 25 m/s for 10 s, then -6 m/s² to rest, then 20 s at rest.

The trace is given by its four knots; the loader interpolates speed linearly
onto the Ts grid and integrates position, so the braking is at -6 m/s²
exactly except in the one step that contains the stop (14.1667 s).

    python scripts/make_sudden_brake_trace.py
"""

from pathlib import Path

V0_MPS = 25.0
DECEL_MPS2 = 6.0
T_BRAKE_S = 10.0
T_REST_S = 20.0


def main() -> None:
    t_stop = T_BRAKE_S + V0_MPS / DECEL_MPS2
    rows = [(0.0, V0_MPS), (T_BRAKE_S, V0_MPS), (t_stop, 0.0), (t_stop + T_REST_S, 0.0)]
    out = Path(__file__).resolve().parents[1] / "traces" / "sudden_brake_6mps2.csv"
    out.write_text("t_s,speed_mps\n" + "".join(f"{t:.6f},{v:.6f}\n" for t, v in rows))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
