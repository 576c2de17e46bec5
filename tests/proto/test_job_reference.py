"""docs/job-reference.md is generated from proto/job.schema.json: keep them in step."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_job_reference_is_generated_from_the_current_schema():
    fresh = subprocess.run([sys.executable, str(ROOT / "proto/tools/job_reference.py")],
                           check=True, capture_output=True, text=True).stdout
    committed = (ROOT / "docs/job-reference.md").read_text()
    assert committed == fresh, "docs/job-reference.md is stale: run python proto/tools/job_reference.py > docs/job-reference.md"
