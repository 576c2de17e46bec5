"""Makes proto/python importable without installing it (the bindings are plain files)."""
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "proto" / "python"))
sys.path.insert(0, str(ROOT / "tests"))  # fabric_testbed: the closed fabric's test credentials
