import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_readme_results_section_is_generated_from_docs_results():
    check = subprocess.run([sys.executable, "-m", "benchmarks.readme_results", "--check"], capture_output=True,
                           text=True, cwd=ROOT)
    assert check.returncode == 0, check.stderr
