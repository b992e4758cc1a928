"""Paths the tests share."""

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
TRACES = ROOT / "traces"
SHARED_DATA = ROOT.parent / "shared" / "data"


def closed_loop_scenarios() -> list[str]:
    """Names of the bundled closed-loop scenario files (offline benchmark configs excluded)."""
    import yaml

    return sorted(p.name for p in CONFIGS.glob("*.yaml") if "controllers" in (yaml.safe_load(p.read_text()) or {}))


def trace_csv(t_s, speed_mps) -> str:
    """The text of a target-trace CSV file (t_s, speed_mps) for the given samples."""
    return "t_s,speed_mps\n" + "".join(f"{a:g},{b:.4f}\n" for a, b in zip(t_s, speed_mps))
