"""Paths the tests share."""

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
TRACES = ROOT / "traces"
SHARED_DATA = ROOT.parent / "shared" / "data"
