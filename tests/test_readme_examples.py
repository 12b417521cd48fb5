"""The README's Python blocks, run in order twice in one process, from a folder outside the checkout."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_readme_python_blocks_run_twice_in_order(tmp_path):
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(encoding="utf-8"), re.S)
    assert len(blocks) >= 3
    (tmp_path / "designs").symlink_to(ROOT / "designs")
    script = "\n".join(blocks)
    code = f"for _ in range(2):\n    exec(compile({script!r}, 'README.md', 'exec'), {{}})\nprint('ok')\n"
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().endswith("ok")
