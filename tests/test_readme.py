"""The README's example runs and prints what it says; CI runs the README's commands."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_readme_example_runs_and_matches_its_comment():
    code = re.search(r"```python\n(.*?)```", README, re.S).group(1)
    assert len(code.strip().splitlines()) <= 16
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    iters, rest = out.stdout.split(maxsplit=1)
    assert int(iters) > 0
    assert re.fullmatch(r"\[2\.\s+0\.5\]\s*", rest), out.stdout


def test_ci_runs_the_readme_commands():
    blocks = re.findall(r"```bash\n(.*?)```", README, re.S)
    ci = (ROOT / ".ci" / "run").read_text()
    assert len(blocks) >= 2
    for cmd in blocks[:2]:
        assert cmd.strip() in ci, cmd
