import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_readme_results_section_is_generated_from_docs_results():
    check = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "readme_results.py"), "--check"],
                           capture_output=True, text=True)
    assert check.returncode == 0, check.stderr
